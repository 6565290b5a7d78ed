"""Sampling-based optimisers over action sequences: CEM and iCEM.

Both minimise ``score(candidates) -> costs`` over arrays (T, D) within per-dimension
bounds [low, high]. ``score`` gets all candidates of an iteration at once, (N, T, D),
so that a video model predicts them in one batched call.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

Score = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class CEMConfig:
    """Visual Foresight's cross-entropy method (FACTS section 6)."""

    iterations: int = 3
    samples: int = 200
    elites: int = 10


@dataclass(frozen=True)
class ICEMConfig:
    """iCEM (Pinneri et al. 2020): coloured noise, population decay, elite keeping and shifting."""

    iterations: int = 3
    samples: int = 200  # population of the first iteration
    elites: int = 10
    noise_beta: float = 2.5  # power-law exponent of the noise spectrum along time (0: white)
    population_decay: float = 1.25  # N_i = max(2 K, N / decay^i)
    keep_elites: float = 0.3  # fraction of elites carried into the next iteration and control step
    momentum: float = 0.1  # weight of the previous mean and std in each refit


@dataclass
class PlanResult:
    best: np.ndarray  # (T, D) lowest-cost candidate seen
    cost: float
    rollouts: int  # candidates scored
    costs_per_iteration: list[float] = field(default_factory=list)


def cem(score: Score, mean: np.ndarray, std: np.ndarray, low: np.ndarray, high: np.ndarray, cfg: CEMConfig,
        rng: np.random.Generator) -> PlanResult:
    """Sample around (mean, std), keep the ``elites`` best, refit the Gaussian, repeat."""
    mean, std = np.array(mean, float), np.array(std, float)
    best, best_cost, rollouts, history = mean, np.inf, 0, []
    for _ in range(cfg.iterations):
        candidates = np.clip(mean + std * rng.standard_normal((cfg.samples, *mean.shape)), low, high)
        costs = np.asarray(score(candidates), float)
        rollouts += len(candidates)
        order = np.argsort(costs)
        elites = candidates[order[: cfg.elites]]
        mean, std = elites.mean(0), elites.std(0)
        if costs[order[0]] < best_cost:
            best, best_cost = candidates[order[0]], float(costs[order[0]])
        history.append(best_cost)
    return PlanResult(best, best_cost, rollouts, history)


def colored_noise(beta: float, shape: tuple[int, int, int], rng: np.random.Generator) -> np.ndarray:
    """Gaussian noise (N, T, D) whose power spectrum along T falls as 1 / f^beta, with unit
    variance over the batch. The zero frequency keeps the lowest band's power: a sequence's
    noise has a non-zero mean, so that candidates can move as a whole."""
    n, t, d = shape
    freqs = np.fft.rfftfreq(t)
    freqs[0] = freqs[1] if t > 1 else 1.0
    scale = freqs ** (-beta / 2)
    spectrum = (rng.standard_normal((n, d, len(freqs))) + 1j * rng.standard_normal((n, d, len(freqs)))) * scale
    noise = np.swapaxes(np.fft.irfft(spectrum, n=t, axis=-1), 1, 2)
    return noise / (noise.std(axis=(0, 1), keepdims=True) + 1e-12)


class ICEM:
    """iCEM with its state between control steps: call :meth:`plan`, execute, call :meth:`shift`."""

    def __init__(self, cfg: ICEMConfig, init_mean: np.ndarray, init_std: np.ndarray, low: np.ndarray,
                 high: np.ndarray, rng: np.random.Generator):
        self.cfg, self.low, self.high, self.rng = cfg, low, high, rng
        self.init_mean, self.init_std = np.array(init_mean, float), np.array(init_std, float)
        self.mean, self.kept = self.init_mean.copy(), np.empty((0, *self.init_mean.shape))

    def plan(self, score: Score) -> PlanResult:
        cfg = self.cfg
        mean, std = self.mean.copy(), self.init_std.copy()
        best, best_cost, rollouts, history = mean, np.inf, 0, []
        n_keep = max(1, int(round(cfg.keep_elites * cfg.elites)))
        for i in range(cfg.iterations):
            population = max(2 * cfg.elites, int(cfg.samples / cfg.population_decay**i))
            noise = colored_noise(cfg.noise_beta, (population, *mean.shape), self.rng)
            candidates = [np.clip(mean + std * noise, self.low, self.high), self.kept]
            if i == cfg.iterations - 1:
                candidates.append(np.clip(mean, self.low, self.high)[None])
            candidates = np.concatenate(candidates)
            costs = np.asarray(score(candidates), float)
            rollouts += len(candidates)
            order = np.argsort(costs)
            elites = candidates[order[: cfg.elites]]
            mean = cfg.momentum * mean + (1 - cfg.momentum) * elites.mean(0)
            std = cfg.momentum * std + (1 - cfg.momentum) * elites.std(0)
            self.kept = elites[:n_keep]
            if costs[order[0]] < best_cost:
                best, best_cost = candidates[order[0]], float(costs[order[0]])
            history.append(best_cost)
        self.mean = mean
        return PlanResult(best, best_cost, rollouts, history)

    def shift(self) -> None:
        """Warm start for the next control step: drop the executed first step of the mean and
        of the kept elites, and append the initial mean at the end."""
        tail = self.init_mean[-1:]
        self.mean = np.concatenate([self.mean[1:], tail])
        if len(self.kept):
            self.kept = np.concatenate([self.kept[:, 1:], np.repeat(tail[None], len(self.kept), 0)], axis=1)
