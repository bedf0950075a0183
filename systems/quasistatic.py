"""The quasistatic prober: the paper's probing procedure answered by posed contact queries.

The fast fidelity of the palpation station. Where the ``ProbeSequencer``
drives the simulated robot through the procedure, this system carries out
the same four steps (Ayvali et al., Sec. IV) on a probe posed in the same
tissue, at zero velocity, one probe per update event:

1. "a 0.5 N contact under hybrid force/motion control": the ball descends
   along z above the target until the normal force reaches 0.5 N (the
   contact found by a bracketed root search on the posed force, as the
   force loop would settle there);
2. "the surface normal from the direction of the force": the mean of the
   hold's sensor samples at that contact, n = f / |f|;
3. "retreat and re-approach along the normal to the zero-force contact":
   the guarded re-approach replayed sample by sample along the line
   through the contact along n, as the sequencer runs it (noisy or not):
   on until the 3-sample mean passes the touch threshold times
   ``touch_fit_extra``, and the touch is the onset of a fit to the whole
   approach (``systems.estimation.touch``), placed where the approach's
   position readings say (``systems.procedure.touch_position``);
4. 10 steps of 0.3 mm along -n from that touch, each posed exactly (no
   servo deflection), recording the measured position and force.

The sensor is the scenario's: the same noise (seeded, in the context),
bias, range, and the same rules (``systems.procedure``: the touch
threshold, the faults, the record) as the dynamic probe. Like the
sequencer, it starts a probe only once the estimator has taken in the last
record (``probes_observed``). The posed queries run on a context of the
posed world that the prober owns (``StaticProbe.query``), never on another
diagram's. What the posing leaves out is the
dynamics: the controller's tracking error and the servo's shortfall
against stiff tissue, friction during the press, the tissue's damping, the
sensor's lag. ``analysis/fidelity.py`` measures what that changes.

Frames: W the world (= the robot frame R); B the ball's centre.
"""

import copy

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import BasicVector, LeafSystem
from scipy.optimize import brentq

from systems.estimation.touch import touch_onset
from systems.procedure import (
    NO_TOUCH_NOTE,
    no_tissue_note,
    normal_from_force,
    probe_record,
    sensor_fault,
    step_point,
    touch_extra,
    touch_position,
    touch_threshold,
)

_UP = np.array([0.0, 0.0, 1.0])


def DeclareProberOutputs(system, state):
    """A prober's outputs, read from its abstract ``state`` (an object with
    ``record`` and ``done``): ``probe_record`` (the last finished record,
    None before) and ``probes_done``. Every prober the station can hold (the
    quasistatic one, the hardware interface's) has them."""
    ticket = {system.abstract_state_ticket(state)}

    def read(context):
        return context.get_abstract_state(state).get_value()

    system.DeclareAbstractOutputPort(
        "probe_record",
        lambda: Value(object()),
        lambda context, out: out.set_value(read(context).record),
        prerequisites_of_calc=ticket,
    )
    system.DeclareVectorOutputPort(
        "probes_done",
        BasicVector(1),
        lambda context, out: out.SetFromVector([read(context).done]),
        prerequisites_of_calc=ticket,
    )


class _ProberState:
    """What the prober has done: the probe count, the last record, the noise generator."""

    def __init__(self, seed):
        self.done = 0
        self.record = None
        self.rng = np.random.default_rng(seed)

    def __deepcopy__(self, memo):
        other = _ProberState.__new__(_ProberState)
        other.done = self.done
        other.record = self.record  # a finished record is never changed
        other.rng = copy.deepcopy(self.rng)
        return other


class QuasistaticProber(LeafSystem):
    """One probe per update event, by posed contact queries.

    Args:
        probe: The posed tissue: an object whose ``force(p_WB)`` returns the
            tissue's force on the ball (N, W) with its centre at p_WB - e.g.
            ``diagrams.static_probe.StaticProbe`` of the scenario, whose
            ``query()`` gives the prober a posed context of its own (and
            whose ``show`` draws each probe on its Meshcat, in a publish).
        config: The ``ProbingConfig`` (the procedure, the force limit, the
            sensor's range and noise, the safe height and floor).
        probe_radius: The ball's radius, m.
        period: Simulated time per probe (the update period), s.
        sensor: The scenario's ``SensorConfig`` (bias and seed; noise and
            range are taken from ``config``), or None.
        start_height: Optional callable (x, y) -> z at which the descent may
            start, m (e.g. the organ's top under the target plus the
            radius and a margin); the safe height when it returns NaN.
        sample_period: The sequencer's sampling period, s: the hold averages
            ``hold_s / sample_period`` samples, and the noisy re-approach
            advances ``touch_speed * sample_period`` per sample.

    Ports (inputs):
        target (3): the next target's (x, y, -) in W.
        probes_observed (1): records the target's source has taken in; a
            probe starts only when it equals probes_done.

    Ports (outputs):
        probe_record (abstract): the last finished ProbeRecord (None before).
        probes_done (1): how many probes have finished.
    """

    # Descent: coarse step of the search for the 0.5 N contact, m.
    _DESCENT_STEP = 1e-3
    # The contact and touch points are found to this, m.
    _XTOL = 1e-7
    # The re-approach's force between posed queries this far apart is
    # interpolated linearly, m: a convex rise read through 0.1 mm knots
    # starts up to 0.05 mm early, through 10 um knots 5 um.
    _KNOT = 1e-5
    # ... down to this depth under the free point (``_free_from``); deeper,
    # each knot is _KNOT_GROWTH farther from the free point than the last.
    # A contact law f = c d^p read through knots h apart errs by about
    # p (p - 1) / 8 (h / d)^2 of itself: 0.25 % at h = 0.1 d and p = 2,
    # where the sensor's 0.1 N noise is some 10 % of the force at the
    # touch threshold. The 10 um knots all the way down had cost a contact
    # query every 10 um of a press of 2-3 mm: on the shared liver at the
    # paper's noise (a query 2.8 ms), 97 of a session's 152 s.
    _FINE_DEPTH = 1e-4
    _KNOT_GROWTH = 0.1

    def __init__(
        self,
        probe,
        config,
        probe_radius,
        period=0.05,
        sensor=None,
        start_height=None,
        sample_period=2e-3,
    ):
        super().__init__()
        if not np.isfinite(config.safe_height_m):
            raise ValueError(
                "ProbingConfig.safe_height_m is not set: give the z (m, world) that clears "
                "the organ (diagrams.probing.safe_height computes it)"
            )
        self._probe = probe
        # The posed queries' own context (a plain force model has none).
        self._query = probe.query() if hasattr(probe, "query") else probe
        self._period = period
        self._c = config
        self._r = probe_radius
        self._start_height = start_height
        self._n_hold = max(1, int(round(config.hold_s / sample_period)))
        self._touch_step = config.touch_speed_m_per_s * sample_period
        self._touch = touch_threshold(config)
        zero = np.zeros(3)
        self._p_bias = zero if sensor is None else np.asarray(sensor.position_bias_m, float)
        self._f_bias = zero if sensor is None else np.asarray(sensor.force_bias_N, float)
        seed = 0 if sensor is None else sensor.seed
        self._target = self.DeclareVectorInputPort("target", 3)
        self._observed = self.DeclareVectorInputPort("probes_observed", 1)
        self._state = self.DeclareAbstractState(Value(_ProberState(seed)))
        # The first probe at t = period: the estimator has published its first target.
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, period, self.Update)
        if getattr(probe, "show", None) is not None:
            # Drawing is output, not state: a publish after the update.
            self._drawn = 0
            self.DeclarePeriodicPublishEvent(period, period, self.Draw)
        DeclareProberOutputs(self, self._state)

    def _read(self, context):
        return context.get_abstract_state(self._state).get_value()

    def GetNoiseState(self, context):
        """The sensor noise generator's state in ``context`` (JSON-able): with
        ``SetResumeState`` a resumed session draws the noise the
        uninterrupted one would have drawn."""
        return self._read(context).rng.bit_generator.state

    def SetResumeState(self, context, records, noise_state=None):
        """Set the prober's state in ``context`` to after ``records`` (a
        resumed session's log): that many probes done, the last one's record
        on the port, and the noise generator as ``GetNoiseState`` gave it
        after the last of them (None: drawn afresh from the seed, so the
        noise differs from the uninterrupted session's)."""
        s = copy.deepcopy(self._read(context))
        s.done = len(records)
        s.record = records[-1] if records else None
        if noise_state is not None:
            s.rng.bit_generator.state = noise_state
        context.get_mutable_abstract_state(self._state).set_value(s)

    def Update(self, context, state):
        s = state.get_mutable_abstract_state(self._state).get_mutable_value()
        if int(self._observed.Eval(context)[0]) < s.done:
            return  # the last record is not taken in yet: its target may change
        target = np.asarray(self._target.Eval(context), dtype=float)
        s.record = self.probe(target, s.done, s.rng, context.get_time())
        s.done += 1

    def Draw(self, context):
        """For a recording: each new probe above its contact, then at its deepest sample."""
        s = self._read(context)
        if s.done == self._drawn or s.record is None:
            return
        self._drawn = s.done
        if s.record.n_samples:
            t = context.get_time()
            n = s.record.normal
            self._probe.show(s.record.contact_point + (self._r + 5e-3) * n, t - 0.5 * self._period)
            self._probe.show(s.record.positions[-1] + self._r * n, t)

    # -- the procedure, on posed queries -------------------------------------

    def _sense(self, rng, p, f):
        """Measured position and force: bias, noise and the range, as the sensors."""
        c = self._c
        p_m = p + self._p_bias + c.position_noise_m * rng.standard_normal(3)
        f_m = f + self._f_bias + c.force_noise_N * rng.standard_normal(3)
        return p_m, np.clip(f_m, -c.force_saturation_N, c.force_saturation_N)

    def probe(self, target, probe_id, rng, t=0.0):
        """The four steps at one target; returns its ProbeRecord."""
        c = self._c

        def record(status, note, normal=None, contact=None, positions=(), forces=()):
            times = t + c.settle_s * np.arange(1, len(positions) + 1)
            return probe_record(
                probe_id, status, note, target, self._r, normal, contact, positions, forces, times
            )

        force = self._query.force
        x, y = float(target[0]), float(target[1])

        def f_up(z):
            return float(force([x, y, z]) @ _UP)

        # Step 1: the guarded descent along z, then the 0.5 N contact.
        z_hi = c.safe_height_m
        if self._start_height is not None:
            z0 = float(self._start_height(x, y))
            if np.isfinite(z0):
                z_hi = min(z_hi, z0)
        start = f_up(z_hi)
        if not np.isfinite(start) or start >= c.contact_force_N:
            z_hi = c.safe_height_m
        z = z_hi
        while True:
            z_lo = z - self._DESCENT_STEP
            value = f_up(z_lo)
            if not np.isfinite(value):
                return record("sensor_fault", "the force or position reading is NaN")
            if value >= c.contact_force_N:
                break
            if z_lo < c.floor_m:
                return record("no_contact", no_tissue_note(c))
            z = z_lo
        z_c = brentq(lambda zz: f_up(zz) - c.contact_force_N, z_lo, z, xtol=self._XTOL)
        p_c = np.array([x, y, z_c])
        # Step 2: the normal from the mean force of the hold.
        f_true = force(p_c)
        samples = [self._sense(rng, p_c, f_true)[1] for _ in range(self._n_hold)]
        for f_m in samples:
            fault = sensor_fault(c, f_m)
            if fault:
                return record(*fault)
        n = normal_from_force(np.mean(samples, axis=0))

        # Step 3: re-approach along n to the zero-force contact.
        def f_n(u):  # the normal force with the ball u along +n from the 0.5 N contact
            return float(force(p_c + u * n) @ n)

        u_out = self._DESCENT_STEP
        while f_n(u_out) > 0.5 * c.touch_force_N:
            u_out += self._DESCENT_STEP
            if u_out > 10e-3:
                return record("no_contact", "no zero-force contact along the normal", normal=n)
        u_touch = brentq(lambda u: f_n(u) - c.touch_force_N, 0.0, u_out, xtol=self._XTOL)
        u_free = self._free_from(f_n, u_touch, u_out)
        found = self._guarded_touch(rng, f_n, float(self._f_bias @ n), u_touch, u_free)
        if found is None:
            return record("no_contact", NO_TOUCH_NOTE, normal=n)
        u_touch, n_approach = found
        # The touch as the sensors read it (touch_position): the commanded
        # line's point at the onset, offset by the mean of the approach's
        # position readings about that line. The steps start from it, as the
        # sequencer's do.
        touch_read = touch_position(
            p_c + u_touch * n,
            self._p_bias + c.position_noise_m * rng.standard_normal((n_approach, 3)),
        )
        touch_true = touch_read - self._p_bias
        contact = touch_read - self._r * n
        # Step 4: 10 steps of 0.3 mm along -n, measured.
        positions, forces = [], []
        for k in range(1, c.n_steps + 1):
            p = step_point(touch_true, n, k, c)
            p_m, f_m = self._sense(rng, p, force(p))
            fault = sensor_fault(c, f_m, n_samples=len(positions))
            if fault:
                return record(*fault, n, contact, positions, forces)
            positions.append(p_m - self._r * n)
            forces.append(f_m)
        return record("ok", "", n, contact, positions, forces)

    def _free_from(self, f_n, u_touch, u_out):
        """A distance out along n from which the ball is off the tissue (f_n
        exactly 0 there and on to ``u_out``), to a knot: the guarded
        approach's force is then 0 without a contact query, as it is from
        ``u_out`` on. Bisection between the touch threshold's point and
        ``u_out``; ``u_out`` itself when the force there is not 0."""
        if f_n(u_out) != 0.0:
            return u_out
        lo, hi = u_touch, u_out
        while hi - lo > self._KNOT:
            mid = 0.5 * (lo + hi)
            if f_n(mid) != 0.0:
                lo = mid
            else:
                hi = mid
        return hi

    def _guarded_touch(self, rng, f_n, bias, u_touch, u_out):
        """The guarded re-approach, sample by sample (noisy or not).

        The probe advances ``touch_speed * sample_period`` per sample from
        ``retreat_m`` outside the surface; as in the sequencer, it presses
        on until the 3-sample mean of the noisy normal force passes
        ``touch_fit_extra`` times the touch threshold, and the touch is the
        onset of the fit to all of the approach's samples
        (``systems.estimation.touch``). The true force between posed knots
        is interpolated linearly: ``_KNOT`` apart down to ``_FINE_DEPTH``
        under ``u_out``, then each ``_KNOT_GROWTH`` deeper than the last.

        Args:
            u_out: From this distance out along n the ball is off the tissue
                (``_free_from``): the force there is 0, not queried; the
                knots' depths are counted from it.

        Returns:
            (the onset's distance out along n from the 0.5 N contact, m; the
            approach's sample count), or None when no touch was felt.
        """
        c = self._c
        knots = {0: 0.0}
        fine = int(round(self._FINE_DEPTH / self._KNOT))
        growth = np.log1p(self._KNOT_GROWTH)

        def depth(k):
            # The k-th knot's depth under u_out (the free point), m.
            if k <= fine:
                return k * self._KNOT
            return self._FINE_DEPTH * np.exp((k - fine) * growth)

        def true_force(u):
            d = u_out - u
            if d <= 0:
                return 0.0
            if d < self._FINE_DEPTH:
                k = int(d // self._KNOT)
            else:
                k = fine + int(np.log(d / self._FINE_DEPTH) // growth)
            for key in (k, k + 1):
                if key not in knots:
                    knots[key] = f_n(u_out - depth(key))
            a, b = depth(k), depth(k + 1)
            w = (d - a) / (b - a)
            return (1 - w) * knots[k] + w * knots[k + 1]

        u_start = u_touch + max(c.retreat_m, 3 * self._touch_step)
        u = u_start
        window, advance, forces = [], [], []
        while u > -10e-3:
            sample = true_force(u) + bias + c.force_noise_N * rng.standard_normal()
            advance.append(u_start - u)
            forces.append(sample)
            window = (window + [sample])[-3:]
            # The window's mean, as np.mean sums and divides (the same bits),
            # without its cost on a sample of a hundred each probe.
            if len(window) == 3 and sum(window) / 3 > self._touch * touch_extra(c):
                return u_start - touch_onset(advance, forces, c.touch_onset_power), len(advance)
            u -= self._touch_step
        return None
