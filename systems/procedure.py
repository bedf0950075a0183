"""The probing procedure's rules, shared by both fidelities (no Drake here).

Ayvali et al., Sec. IV: (1) a 0.5 N contact under hybrid force/motion
control; (2) the surface normal from the direction of the contact force;
(3) retreat and re-approach along the normal to the zero-force contact; (4)
10 steps of 0.3 mm along the normal, recording position and force. The
``ProbeSequencer`` carries them out on the simulated robot, the
``QuasistaticProber`` on posed contact queries; both take from here what a
probe is and when it ends:

- the procedure's parameters (``ProbingConfig``);
- when a touch is felt (``touch_threshold``: raised to 4 sigma of a
  3-sample mean under sensor noise, and pressed on to ``touch_fit_extra``
  times that before the onset is fitted; ``systems.estimation.touch``);
- the touch's position from the approach's readings (``touch_position``),
  the normal from the hold (``normal_from_force``) and the depth steps
  (``step_point``, from the touch as read);
- the faults and their notes (``sensor_fault``: NaN, saturation, the force
  limit; ``timed_out``; the two ``no_contact`` notes);
- the record a probe ends with (``probe_record``: a failed probe keeps no
  samples, a force-limited probe keeps those before the limit).
"""

from dataclasses import dataclass

import numpy as np

from systems.estimation.probe_log import ProbeRecord


@dataclass
class ProbingConfig:
    """The probing procedure's parameters (the paper's values by default)."""

    # Step 1: the contact force reached under hybrid control before the normal is read, N.
    contact_force_N: float = 0.5
    # ... within this band for settle_s before the hold starts, N.
    contact_tolerance_N: float = 0.01
    # Step 2: how long the contact force is averaged for the normal, s.
    hold_s: float = 0.05
    # Step 3: how far the probe retreats along n past where it first felt
    # the tissue (so the re-approach starts in free space), m.
    retreat_m: float = 0.5e-3
    # ... and the speed of the guarded re-approach along -n, m/s (more
    # samples of the rise for the onset fit: at the paper's noise, on
    # Example 2, 2 mm/s against 4 took the touches' spread against the true
    # surface from 0.21 to 0.17 mm in the dynamic fidelity (24 touches; 4
    # mm/s also lost one probe to no_contact) and from 0.20 to 0.18 mm in
    # the quasistatic one (80 touches); 1 mm/s gave 0.17 there).
    touch_speed_m_per_s: float = 2e-3
    # ... and the normal force that marks the touch (raised above the
    # sensor's noise, see touch_threshold), N.
    touch_force_N: float = 0.0005
    # ... and, under sensor noise, how the touch is told: the probe presses
    # on until the force's 3-sample mean passes this multiple of the raised
    # threshold, and the touch is the onset of a fit to the whole
    # re-approach, f = f0 + a max(0, s - s0)^p (systems.estimation.touch),
    # with p the contact law's exponent near the touch (2: Drake's
    # hydroelastic ball; 1.5: Hertz). The threshold alone reads the touch
    # about 0.9 mm in at 0.1 N of noise. The fit's error is its noise and
    # its law's: pressing further gives it more of the rise but, over an
    # inclusion that stiffens the rise, reads the touch deeper; stopping
    # sooner leaves it too little rise to tell. 1.5 against 2: in the
    # quasistatic fidelity (Example 2, seeds 0-1, 80 touches against the
    # true surface) the gap between touches on stiff and on soft spots fell
    # from 0.22 to 0.11 mm, but in the dynamic one (24 touches) the spread
    # rose from 0.17 to 0.29 mm with four touches 0.6 to 1.1 mm in: 2 stays.
    touch_fit_extra: float = 2.0
    touch_onset_power: float = 2.0
    # Step 4: the depth steps along -n from the touch, m, and their number.
    step_m: float = 0.3e-3
    n_steps: int = 10
    # Dwell at each step before its sample is taken, s (also the press's
    # settle time in the contact band). 10 ms against 20 ms: the same
    # line-fit stiffness on every scenario (analysis/bench_probe_cycle.py),
    # 0.1 s less a probe.
    settle_s: float = 0.01
    # Free-space moves: the height they run at, m (in W; NaN: computed from
    # the organ under the ROI, diagrams.probing.safe_height), and the speed
    # of the guarded descent to the first contact, m/s (the robot's limit:
    # the 3-sample touch then overshoots by about 0.6 mm, which the press
    # takes back; the contact point is found again on the re-approach).
    safe_height_m: float = float("nan")
    descent_speed_m_per_s: float = 0.1
    # The lowest z the descent may reach before the probe is no_contact, m.
    floor_m: float = -0.05
    # Faults: the largest force (N; the real silicone set hit its limit
    # around 5 N over its stiffest feature), and the longest probe (s).
    force_limit_N: float = 10.0
    time_limit_s: float = 12.0
    # The sensor's range and noise, to tell a fault and to set the touch
    # (a scenario's station copies them from its sensor).
    force_saturation_N: float = 20.0
    force_noise_N: float = 0.0
    # The position sensor's noise, to tell when a move has arrived, m.
    position_noise_m: float = 0.0
    # The controller's speed limit for moves (a move takes at least its
    # length over this), m/s.
    move_speed_m_per_s: float = 0.1

    def validate(self, label="probing"):
        """Raise ValueError naming the first field that is wrong."""
        positive = (
            "contact_force_N",
            "hold_s",
            "touch_speed_m_per_s",
            "touch_force_N",
            "touch_fit_extra",
            "touch_onset_power",
            "step_m",
            "settle_s",
            "descent_speed_m_per_s",
            "force_limit_N",
            "time_limit_s",
            "force_saturation_N",
            "move_speed_m_per_s",
        )
        for name in positive:
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"{label}.{name}: {value} must be positive")
        if self.n_steps < 2:
            raise ValueError(f"{label}.n_steps: {self.n_steps}: a line fit needs 2 steps or more")
        for name in ("contact_tolerance_N", "retreat_m", "force_noise_N", "position_noise_m"):
            if getattr(self, name) < 0:
                raise ValueError(f"{label}.{name}: must not be negative")
        if self.force_limit_N <= self.contact_force_N:
            raise ValueError(
                f"{label}.force_limit_N: {self.force_limit_N} N is not above the "
                f"{self.contact_force_N} N contact force"
            )
        return self


# The notes of the two ways a probe finds no tissue.
NO_TISSUE_NOTE = "no tissue down to the travel limit z = {floor_mm:.1f} mm"
NO_TOUCH_NOTE = "no touch re-approaching along the normal (the surface moved?)"


def no_tissue_note(config):
    return NO_TISSUE_NOTE.format(floor_mm=config.floor_m * 1e3)


def touch_threshold(config):
    """The normal force that marks a touch, N: the configured one, raised to
    4 sigma of a 3-sample mean of the noisy sensor."""
    return max(config.touch_force_N, 4 * config.force_noise_N / np.sqrt(3))


def touch_extra(config):
    """How far past the threshold the re-approach presses before the onset
    fit. Without noise too: the threshold (0.5 mN) is crossed about 0.05 mm
    in, which the onset fit takes back (noise-free Example 2, 80 touches:
    the touches' mean offset from the true surface went from -0.12 to
    -0.03 mm, the registration of two 40-probe sessions from 0.24 and 0.28
    to 0.16 and 0.09 mm)."""
    return config.touch_fit_extra


def touch_position(line_point, offsets):
    """Step 3's touch as the position sensor reads it.

    The re-approach runs along a commanded line; the onset fit says where on
    that line the touch was. The robot's position there is that point plus
    its offset from the line, read over the whole approach (the mean of the
    position readings' offsets from their commanded points), not from the
    one reading at the touch: at the paper's 0.3 mm of position noise, one
    reading is 0.3 mm off, the mean of a hundred 0.03 mm.

    Args:
        line_point: (3,) the commanded line's point at the onset, m.
        offsets: (k, 3) each approach sample's position reading less its
            commanded point, m.
    """
    offsets = np.reshape(np.asarray(offsets, dtype=float), (-1, 3))
    return np.asarray(line_point, dtype=float) + offsets.mean(axis=0)


def normal_from_force(mean_force):
    """Step 2: the outward surface normal from the hold's mean force, n = f / |f|."""
    f = np.asarray(mean_force, dtype=float)
    return f / np.linalg.norm(f)


def step_point(touch, normal, k, config):
    """Step 4: the ball centre at the k-th depth step (1-based) below the touch."""
    return np.asarray(touch, dtype=float) - k * config.step_m * np.asarray(normal, dtype=float)


def sensor_fault(config, force, position=None, n_samples=0):
    """The sensor rules: a NaN reading, a saturated one, then the force limit.

    Returns:
        (status, note), or None when the reading is fine.
    """
    f = np.asarray(force, dtype=float)
    finite = np.all(np.isfinite(f)) and (position is None or np.all(np.isfinite(position)))
    if not finite:
        return "sensor_fault", "the force or position reading is NaN"
    if np.any(np.abs(f) >= 0.999 * config.force_saturation_N):
        return "sensor_fault", f"the force sensor saturated at {config.force_saturation_N:g} N"
    if np.linalg.norm(f) > config.force_limit_N:
        return (
            "force_limit",
            f"|f| = {np.linalg.norm(f):.2f} N passed the {config.force_limit_N:g} N limit "
            f"after {n_samples} samples",
        )
    return None


def timed_out(config, elapsed_s, phase):
    """(status, note) once a probe has run past its time limit, else None."""
    if elapsed_s > config.time_limit_s:
        return "timeout", f"the probe took longer than {config.time_limit_s:g} s (in {phase})"
    return None


# Statuses whose probe keeps no samples (a force-limited probe keeps those
# before the limit).
_NO_SAMPLES = ("sensor_fault", "timeout", "no_contact")


def probe_record(
    probe_id,
    status,
    note,
    target,
    probe_radius,
    normal=None,
    contact=None,
    positions=(),
    forces=(),
    times=(),
):
    """The record a probe ends with (see the module docstring)."""
    nan3 = np.full(3, np.nan)
    if status in _NO_SAMPLES:
        positions, forces, times = (), (), ()
    return ProbeRecord(
        probe_id=int(probe_id),
        status=status,
        target=np.asarray(target, dtype=float),
        contact_point=nan3 if contact is None else np.asarray(contact, dtype=float),
        normal=nan3 if normal is None else np.asarray(normal, dtype=float),
        positions=np.reshape(np.asarray(positions, dtype=float), (-1, 3)),
        forces=np.reshape(np.asarray(forces, dtype=float), (-1, 3)),
        times=np.asarray(times, dtype=float).reshape(-1),
        probe_radius=probe_radius,
        note=note,
    )
