"""Implementation effects of a run, as one record: what separates the simulated controller
from one on hardware (issue 20).

:class:`Implementation` holds the values; the closed loop (:mod:`rps3_mj.sim.loop`) applies
them. It is a record of numbers only: this module neither simulates nor draws noise. Units are
SI; x = (phi, theta, Zc) in rad, rad, m as everywhere in the package. Each effect is off by
default, and a record with every effect off (:attr:`Implementation.is_ideal`) is the paper's
loop: the controller samples the true state every plant step and its force acts at once.

The effects, in the order the signal meets them:

* **sensor** -- ``encoder_resolution`` quantises each measured leg length,
  ``l_q = res * round(l / res)`` (the leg-encoder sensor only); ``pose_noise`` and
  ``rate_noise`` add white Gaussian noise of that standard deviation to every component of the
  measured x (rad, rad, m) and of its rate x' (rad/s, rad/s, m/s), independently per sample
  and axis, drawn from ``numpy.random.default_rng(seed)``;
* **controller** -- samples every ``control_period`` and holds its command (zero-order hold);
* **transport** -- the command computed from the sample taken at t_k acts from
  ``t_k + delay`` on;
* **actuator** -- per leg, a first-order lag ``tau F' = F_cmd - F`` with
  ``tau = 1 / (2 pi actuator_bandwidth)`` (the -3 dB bandwidth), and a slew limit
  ``|F'| <= force_rate_limit``.

**Whole plant steps.** The plant is integrated at a fixed step ``dt``; a control period or a
delay can only be a whole number of steps. A value within 1e-9 relative of ``n dt`` is that
``n`` (the rounding ``k * 1e-3`` leaves in a decimal value); anything else is **refused**, not
rounded: the delay and the control period are the quantities a study varies, and a run at
another value than the one asked for would put a stability boundary up to one step off without
saying so. The message names the two admissible neighbours.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["OPTIONS", "STEP_RTOL", "Implementation"]

#: How each field is spelled on the command line (``rps3 simulate``); the messages of
#: :meth:`Implementation.validate` use these names unless given others.
OPTIONS: dict[str, str] = {
    "control_period": "--control-period",
    "delay": "--delay",
    "actuator_bandwidth": "--actuator-bandwidth",
    "force_rate_limit": "--force-rate-limit",
    "encoder_resolution": "--encoder-resolution",
    "pose_noise": "--pose-noise",
    "rate_noise": "--rate-noise",
    "seed": "--seed",
}

#: Relative tolerance of "a whole number of plant steps" (see the module docstring): far above
#: the ~1e-16 relative rounding of a decimal time, far below a step.
STEP_RTOL = 1e-9

_UNITS = {
    "control_period": "s",
    "delay": "s",
    "actuator_bandwidth": "Hz",
    "force_rate_limit": "N/s",
    "encoder_resolution": "m",
    "pose_noise": "(rad, rad, m)",
    "rate_noise": "(rad/s, rad/s, m/s)",
}


@dataclass(frozen=True)
class Implementation:
    """The implementation effects of a run (definitions in the module docstring).

    Build it, then :meth:`validate` it against the run's plant step and duration before
    anything runs (the loop does; so do the CLI and the sweep specs, to refuse a bad value in
    one line).

    Attributes:
        control_period: controller sampling period (s), a whole number of plant steps;
            ``None``: every plant step.
        delay: measurement-to-actuation delay (s), a whole number of plant steps, >= 0.
        actuator_bandwidth: -3 dB bandwidth of the first-order actuator lag per leg (Hz), at
            most the Nyquist rate ``1 / (2 dt)`` of the plant step; ``None``: no lag.
        force_rate_limit: slew limit ``|dF_i/dt|`` per leg (N/s); ``None``: none.
        encoder_resolution: leg-length quantum of the encoders (m); ``None``: exact.
        pose_noise: std of the noise on each measured x component (rad, rad, m), >= 0.
        rate_noise: std of the noise on each measured x' component (rad/s, rad/s, m/s), >= 0.
        seed: seed of the noise generator (int >= 0); ``None``: fresh entropy each run (not
            reproducible).
    """

    control_period: float | None = None
    delay: float = 0.0
    actuator_bandwidth: float | None = None
    force_rate_limit: float | None = None
    encoder_resolution: float | None = None
    pose_noise: float = 0.0
    rate_noise: float = 0.0
    seed: int | None = None

    @property
    def tau(self) -> float | None:
        """Time constant of the actuator lag ``1 / (2 pi actuator_bandwidth)`` (s), or None."""
        if self.actuator_bandwidth is None:
            return None
        return 1.0 / (2.0 * math.pi * self.actuator_bandwidth)

    @property
    def is_ideal(self) -> bool:
        """Every effect off: the paper's loop (a ``control_period`` given explicitly counts as
        an effect even when it equals the plant step; ``steps(dt) == (1, 0)`` tells that)."""
        return self == Implementation(seed=self.seed)

    def validate(
        self,
        dt: float,
        duration: float,
        *,
        sensor: str | None = None,
        names: Mapping[str, str] | None = None,
    ) -> None:
        """Refuse values that make no sense for a run of ``duration`` (s) at plant step
        ``dt`` (s), with one line that names the option and says why.

        Args:
            dt: the plant's integration step (s), > 0.
            duration: the run's simulated time (s), > 0.
            sensor: ``"pose"`` or ``"encoders"`` if known (an encoder resolution needs the
                encoders).
            names: how each field is spelled in the message (default :data:`OPTIONS`; a sweep
                spec passes ``implementation.<field>``).

        Raises:
            ValueError: the first problem, e.g. ``--delay 0.0015 s is not a whole number of
                plant steps (0.001 s): use 0.001 or 0.002``.
        """
        spell = dict(OPTIONS, **(names or {}))
        if not (_real(dt) and dt > 0 and _real(duration) and duration > 0):
            raise ValueError(f"plant step and duration must be > 0 s, got {dt!r} and {duration!r}")
        for name in ("control_period", "actuator_bandwidth", "force_rate_limit",
                     "encoder_resolution"):  # fmt: skip
            v = getattr(self, name)
            if v is not None and not (_real(v) and v > 0):
                raise ValueError(f"{spell[name]} must be a number > 0 {_UNITS[name]}, got {v!r}")
        for name in ("delay", "pose_noise", "rate_noise"):
            v = getattr(self, name)
            if not (_real(v) and v >= 0):
                raise ValueError(f"{spell[name]} must be a number >= 0 {_UNITS[name]}, got {v!r}")
        s = self.seed
        if s is not None and (isinstance(s, bool) or not isinstance(s, int) or s < 0):
            raise ValueError(f"{spell['seed']} must be a whole number >= 0, got {s!r}")
        n_hold, n_delay = self._whole_steps(dt, spell)
        if n_hold * dt > duration * (1 + STEP_RTOL):
            raise ValueError(
                f"{spell['control_period']} {self.control_period:g} s is longer than the run "
                f"({duration:g} s)"
            )
        periods = duration / (n_hold * dt)
        if abs(periods - round(periods)) > STEP_RTOL * max(1.0, periods):
            raise ValueError(
                f"{spell['control_period']} {n_hold * dt:g} s: the run ({duration:g} s) is "
                f"not a whole number of control periods"
            )
        if n_delay * dt >= duration * (1 - STEP_RTOL):
            raise ValueError(
                f"{spell['delay']} {self.delay:g} s is not shorter than the run ({duration:g} s): "
                f"no command would reach the plant"
            )
        nyquist = 1.0 / (2.0 * dt)
        bw = self.actuator_bandwidth
        if bw is not None and bw > nyquist * (1 + STEP_RTOL):
            raise ValueError(
                f"{spell['actuator_bandwidth']} {bw:g} Hz is above the Nyquist rate of the "
                f"plant step ({nyquist:g} Hz for {dt:g} s): a lag that fast cannot be resolved "
                f"(omit the option for an ideal actuator)"
            )
        if self.encoder_resolution is not None and sensor == "pose":
            raise ValueError(
                f"{spell['encoder_resolution']} quantises the leg encoders, but the controller "
                f"reads the pose sensor (use --sensor encoders)"
            )

    def steps(self, dt: float) -> tuple[int, int]:
        """``(n_hold, n_delay)``: the control period and the delay in plant steps of ``dt``
        (s) (``n_hold >= 1``, ``n_delay >= 0``).

        Raises:
            ValueError: either is not a whole number of steps (see the module docstring).
        """
        return self._whole_steps(dt, OPTIONS)

    def _whole_steps(self, dt: float, spell: Mapping[str, str]) -> tuple[int, int]:
        n_hold = 1
        if self.control_period is not None:
            if self.control_period < dt * (1 - STEP_RTOL):
                raise ValueError(
                    f"{spell['control_period']} {self.control_period:g} s is below the plant "
                    f"step ({dt:g} s)"
                )
            n_hold = _whole(self.control_period, dt, spell["control_period"])
        return n_hold, _whole(self.delay, dt, spell["delay"])

    def to_dict(self) -> dict[str, Any]:
        """Strict-JSON metadata: every field, with its unit in the key; ``None`` (an effect
        that is off) stays ``None`` (JSON ``null``); ``tau_s`` is derived."""
        out: dict[str, Any] = {key: getattr(self, name) for name, key in _KEYS.items()}
        out["tau_s"] = self.tau
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Implementation:
        """The record :meth:`to_dict` describes (``tau_s`` is ignored: it is derived)."""
        keys = {v: k for k, v in _KEYS.items()}
        unknown = set(d) - set(keys) - {"tau_s"}
        if unknown:
            raise ValueError(f"unknown implementation key(s): {', '.join(sorted(unknown))}")
        return cls(**{keys[k]: v for k, v in d.items() if k in keys})


#: Field -> key of :meth:`Implementation.to_dict`.
_KEYS = {
    "control_period": "control_period_s",
    "delay": "delay_s",
    "actuator_bandwidth": "actuator_bandwidth_hz",
    "force_rate_limit": "force_rate_limit_N_per_s",
    "encoder_resolution": "encoder_resolution_m",
    "pose_noise": "pose_noise_std",
    "rate_noise": "rate_noise_std",
    "seed": "seed",
}


def _real(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _whole(value: float, dt: float, option: str) -> int:
    """``value`` (s) as a whole number of plant steps ``dt`` (s), or ValueError (module rule)."""
    if not (_real(value) and value >= 0):
        raise ValueError(f"{option} must be a number >= 0 s, got {value!r}")
    n = value / dt
    k = round(n)
    if abs(n - k) > STEP_RTOL * max(1.0, n):
        lo, hi = math.floor(n) * dt, math.ceil(n) * dt
        raise ValueError(
            f"{option} {value:g} s is not a whole number of plant steps ({dt:g} s): use "
            f"{lo:g} or {hi:g} (values between steps are refused, not rounded)"
        )
    return int(k)
