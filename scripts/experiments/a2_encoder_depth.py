"""A2: encoder depth, vgg16_conv3_3 vs vgg16_conv4_3 vs vgg19_conv4_4, same data and steps."""

from scripts.experiments.common import BASELINE, data, evaluate, parser, table, train, write

from vpgo.model import VPGOConfig

ENCODERS = ("vgg16_conv3_3", "vgg16_conv4_3", "vgg19_conv4_4")

if __name__ == "__main__":
    args = parser(__doc__).parse_args()
    grasp = data(args, "grasp")
    names = {e: BASELINE if e == VPGOConfig.encoder else e for e in ENCODERS}
    rows = {e: evaluate(args, names[e], lambda e=e: train(args, names[e], grasp, ["--encoder", e]), grasp)
            for e in ENCODERS}
    write(args, "A2: encoder depth", table(rows))
