"""Sensors between plant and controller: noise, bias and delay (seeded).

The plant's truth goes in, the controller's :class:`Measurement` comes out.
All randomness is drawn from one ``numpy.random.Generator`` made from the
scenario's seed, in a fixed order, so the same scenario and seed give the
same numbers.
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace

import numpy as np

__all__ = ["SensorModel"]


class SensorModel:
    """Applies a :class:`~micbench.scenario.SensorSpec` to each true measurement.

    Parameters
    ----------
    spec : SensorSpec
    control_rate : float
        Hz; the delay is ``round(spec.delay * control_rate)`` samples.
    seed : int
    """

    def __init__(self, spec, control_rate, seed):
        self.spec = spec
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.delay = int(round(spec.delay * control_rate))
        self.pose_noise = np.asarray(spec.pose_noise, float)
        self.pose_bias = np.asarray(spec.pose_bias, float)
        self.rate_noise = np.asarray(spec.rate_noise, float)
        self.wrench_bias = np.asarray(spec.wrench_bias, float)
        self.ideal = (not self.pose_noise.any() and not self.pose_bias.any() and not self.rate_noise.any()
                      and spec.wrench_noise == 0 and not self.wrench_bias.any() and self.delay == 0)
        self._queue = deque()

    def corrupt(self, truth, normal):
        """The truth with this sensor's bias and noise, ``normal(k)`` giving k standard normal draws.

        The draws are taken in a fixed order: the pose (n), the rate (n),
        then each grasp's force components (see :meth:`noise_table`).
        """
        n = len(truth.x)  # 3 planar, 6 spatial
        x = truth.x + self.pose_bias + self.pose_noise * normal(n)
        xd = truth.xd + self.rate_noise * normal(n)
        forces = []
        for f in truth.grasp_forces:
            k = len(f)
            forces.append(f + self.wrench_bias[:k] + self.spec.wrench_noise * normal(k))
        return replace(truth, x=x, xd=xd, grasp_forces=tuple(forces))

    def noise_table(self, samples, per_sample):
        """Every draw :meth:`read` will take over ``samples`` samples, shape (samples, per_sample), in order.

        Drawn from a fresh generator of the same seed, so it holds the same
        numbers as this model's ``rng`` gives (a generator's standard normal
        stream does not depend on how it is split into calls).
        """
        return np.random.default_rng(self.seed).standard_normal((samples, per_sample))

    def read(self, truth):
        """The controller's measurement for this sample, from the plant's truth (a Measurement)."""
        if self.ideal:
            return truth
        seen = self.corrupt(truth, self.rng.standard_normal)
        if self.delay == 0:
            return seen
        self._template = seen
        # the sensor's own pipeline: before enough samples exist, the first one is repeated
        if not self._queue:
            self._queue.extend([seen] * self.delay)
        self._queue.append(seen)
        old = self._queue.popleft()
        return replace(old, t=truth.t)

    # -- the delay line as explicit state (for the linearisation) -------------------
    def snapshot(self):
        """The delay line as it is now, cheaply (the measurements it holds, oldest first); see :meth:`get_state`."""
        return tuple(self._queue)

    def get_state(self, snapshot=None):
        """The delay line's content (now, or of a :meth:`snapshot`), flat; empty without a delay."""
        queue = self._queue if snapshot is None else snapshot
        if not self.delay or not queue:
            return np.zeros(0)
        return np.concatenate([_flatten(m) for m in queue])

    def set_state(self, state):
        """Refill the delay line from :meth:`get_state`'s vector (after at least one :meth:`read`)."""
        if not self.delay:
            return
        size = len(state) // self.delay
        self._queue = deque(_unflatten(state[i * size:(i + 1) * size], self._template) for i in range(self.delay))


def _flatten(m):
    return np.concatenate([m.q, m.v, m.x, m.xd, *m.grasp_forces, m.true_contact_force])


def _unflatten(vec, template):
    out, i = {}, 0
    for name in ("q", "v", "x", "xd"):
        n = len(getattr(template, name))
        out[name], i = vec[i:i + n], i + n
    forces = []
    for f in template.grasp_forces:
        forces.append(vec[i:i + len(f)])
        i += len(f)
    return replace(template, grasp_forces=tuple(forces), true_contact_force=vec[i:i + len(template.true_contact_force)], **out)
