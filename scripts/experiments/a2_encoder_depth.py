"""A2: encoder depth, vgg16_conv3_3 vs vgg16_conv4_3 vs vgg19_conv4_4, same data and steps."""

from common import data, evaluate, parser, table, train, write

ENCODERS = ("vgg16_conv3_3", "vgg16_conv4_3", "vgg19_conv4_4")

if __name__ == "__main__":
    args = parser(__doc__).parse_args()
    grasp = data(args, "grasp")
    rows = {e: evaluate(args, e, train(args, e, grasp, ["--encoder", e]), grasp) for e in ENCODERS}
    write(args, "A2: encoder depth", table(rows))
