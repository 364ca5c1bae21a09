"""`combine`: a weighted sum of its inputs."""

from __future__ import annotations

import math

import numpy as np

from .bundle import RequestBundle
from .facade import Check, LightOp, Param
from .registry import register


def _weights_problem(v):
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        return "must be a list of numbers"
    if not all(math.isfinite(x) and abs(x) <= 1e6 for x in v):
        return "weights must be finite numbers of magnitude at most 1e6"
    return None


class Combine(LightOp):
    """Sum of the inputs' radiance, each scaled by its weight (default 1)."""

    PARAMS = {"weights": Param(list, None, "one weight per input; without it every weight is 1",
                               Check("of finite numbers, |w| <= 1e6", _weights_problem))}
    INPUTS = (1, None)
    READS = ()              # itself nothing: it passes its requests on, so it reads what its inputs read
    READS_INPUTS = True
    RESULT = np.float64     # a weighted sum of rounded inputs, kept exact: its inputs' AOVs add up to it

    def __init__(self, scene, params, inputs, ctx):
        super().__init__(scene, params, inputs, ctx)
        w = self.params["weights"]
        self.weights = [1.0] * len(inputs) if w is None else [float(x) for x in w]
        if len(self.weights) != len(inputs):
            raise ValueError(f"weights: {len(self.weights)} weights for {len(inputs)} inputs")

    def compute(self, requests: RequestBundle) -> np.ndarray:
        total = np.zeros((len(requests), 3))
        for w, op in zip(self.weights, self.inputs):
            total += w * op.compute(requests)
        return total

    @classmethod
    def memory_estimate(cls, params, scene, rows, threads):
        """The running sum and one input's answer, (rows, 3) float64 each, per thread."""
        return [("weights", rows * threads * 48, "")]


register("combine")(Combine)
