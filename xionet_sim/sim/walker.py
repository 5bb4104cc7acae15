"""A procedural, kinematic walker: walking commands in, exact joint jets out.

No physics humanoid walks here without learned control or motion capture (issue 4), so the gait
is kinematic: a stride phase ``phi`` (advancing at ``pi * cadence``) drives harmonic joint
curves fitted to textbook sagittal gait angles (hip, knee, ankle; Perry & Burnfield, "Gait
Analysis", walking and running), a vertical bob at step frequency, lateral sway and pelvis
rotation at stride frequency, arm swing in anti-phase with the legs, and Gabor heel-strike
transients at each foot contact. Commands (speed, turn rate, running) and every random drift or
wobble pass through :class:`~xionet_sim.sim.jet.SmoothFilter`, so all randomness is band-limited
and every joint has an exact velocity and acceleration for ``mj_inverse``.

The walker is incremental (:meth:`Walker.advance` takes the next command for the next ``n``
physics steps) so the sequence generator and the Gymnasium environment share one code path.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import ConfigError
from . import placements as plc
from .humanoid import SLOT_JOINTS, SLOTS, Humanoid
from .jet import PULSE_HALF_SPAN, Jet, SmoothFilter, gabor_pulses, smoothstep5
from .phone_kinematics import LiftState

# ---- gait curves (degrees over one stride, right heel strike at 0) --------------------------
# Key points of sagittal joint angles read off textbook curves; we keep HARMONICS Fourier terms.
HARMONICS = 3
_KEYS = {
    "walk_hip": [(0, 25), (0.15, 20), (0.3, 8), (0.5, -8), (0.6, -10), (0.75, 10), (0.87, 27)],
    "walk_knee": [(0, 5), (0.15, 18), (0.4, 5), (0.55, 20), (0.62, 40), (0.72, 60), (0.85, 35), (0.95, 8)],
    "walk_ankle": [(0, 0), (0.08, -8), (0.4, 10), (0.55, 5), (0.62, -15), (0.75, 0)],
    "run_hip": [(0, 30), (0.2, 10), (0.38, -10), (0.5, -5), (0.7, 40), (0.85, 45)],
    "run_knee": [(0, 20), (0.15, 40), (0.35, 20), (0.55, 70), (0.7, 100), (0.85, 50)],
    "run_ankle": [(0, 5), (0.15, 20), (0.38, -20), (0.6, 0)],
}


def _fourier(keys: list[tuple[float, float]], n: int = HARMONICS) -> np.ndarray:
    """Coefficients ``[c0, a1, b1, ..., an, bn]`` (rad) of the periodic curve through ``keys``."""
    xs = np.array([k[0] for k in keys] + [keys[0][0] + 1.0])
    ys = np.deg2rad([k[1] for k in keys] + [keys[0][1]])
    grid = np.linspace(0.0, 1.0, 256, endpoint=False)
    f = np.interp(grid, xs, ys)
    spec = np.fft.rfft(f) / grid.size
    out = [spec[0].real]
    for h in range(1, n + 1):
        out += [2.0 * spec[h].real, -2.0 * spec[h].imag]
    return np.array(out)


GAIT_COEFFS = {k: _fourier(v) for k, v in _KEYS.items()}


def harmonic(phi: Jet, coeffs: np.ndarray) -> Jet:
    """``c0 + sum_h a_h cos(h phi) + b_h sin(h phi)`` as a jet."""
    out = Jet.const(coeffs[0], phi.x.shape)
    for h in range(1, (len(coeffs) - 1) // 2 + 1):
        hp = phi * float(h)
        out = out + hp.cos() * coeffs[2 * h - 1] + hp.sin() * coeffs[2 * h]
    return out


# ---- walker parameters ---------------------------------------------------------------------

@dataclass(frozen=True)
class WalkerParams:
    """One person's gait; defaults are a mid-range adult. Units SI, angles rad.

    Attributes:
        height_m: standing height (scales the humanoid).
        cadence_hz: steps per second at the preferred walking speed (1.7-2.1).
        step_length_m: step length at the preferred speed (0.6-0.8); preferred speed = product.
        run_cadence_hz: steps per second when running at ``run_speed_mps``: 2.7-3.0 (160-180
            steps/min, the preferred cadence of recreational runners, Heiderscheit et al. 2011,
            Med Sci Sports Exerc 43(2):296); it hardly changes with speed at jogging speeds, runners
            lengthen the step (Cavanagh & Kram 1989, Med Sci Sports Exerc 21(4):467), hence
            ``RUN_CADENCE_SPEED_EXPONENT``.
        run_speed_mps: preferred running speed.
        bob_m: amplitude (half peak-to-peak) of the walking pelvis bob at step frequency.
        run_contact_fraction: ground-contact time over step time when running (0.6-0.72 at
            2-3.5 m/s: contact 0.22-0.27 s of a 0.35-0.37 s step). The running body's vertical
            motion is the spring-mass model's: a half-sine vertical ground reaction force during
            contact, none in flight, peak ``pi / (2 * fraction)`` body weights (Morin et al. 2005,
            J Appl Biomech 21:167, eq. 4: 2.2-2.6 BW), whose mean over a step is one body weight.
        sway_m: amplitude of lateral sway at stride frequency.
        surge_m: amplitude of fore-aft surge at step frequency.
        pelvis_yaw_rad, pelvis_roll_rad: pelvis rotation and list at stride frequency.
        arm_swing_rad: shoulder swing amplitude when walking naturally.
        impact_mps2: peak vertical acceleration of the heel-strike impact (a Gaussian dip of the
            body of width ``IMPACT_SIGMA_S``: its energy sits at 3-8 Hz, the step harmonics).
        heel_strike_mps2: peak of the ringing that follows, at the legs (pelvis gets a third).
        heel_strike_hz: its ringing frequency (10-20 Hz in real traces).
        speed_drift: relative RMS of slow speed drift; weave_radps: RMS of heading weave.
        fidget_rad: RMS of the band-limited joint motion of a standing person (weight shifts,
            a hand that is not a tripod); it fades out as the gait takes over.
        stride_cv: coefficient of variation of the step time: 1.5-3 % in healthy adults walking
            (Hausdorff et al. 1996, J Appl Physiol 80(5):1448) and running (Jordan et al. 2006, Gait
            Posture 24:120). The fluctuation is slow and correlated over many strides (their
            long-range correlation), and at a held speed step length varies with it (people keep
            speed, not step length: Dingwell & Cusumano 2010, PLoS Comput Biol 6:e1000856).
        sway_cv: coefficient of variation of the lateral sway amplitude stride to stride (step-width
            variability is 10-20 %, Owings & Grabiner 2004, J Biomech 37:935).
        impact_cv: coefficient of variation of the foot-strike impact from step to step.
        tremor_radps: RMS angular rate of physiological tremor of a hand holding the phone, at
            ``tremor_hz`` (8-12 Hz; Elble 2003, Clin Neurophysiol 114:624: physiological hand
            tremor is a few tens of micrometres, i.e. hundredths of a degree, hence about
            0.005-0.02 rad/s at 10 Hz). It never fades: a hand is not a tripod when standing either.
        tremor_hz: centre frequency of that tremor.
        jolt_hz: frequency of the brief rocking of a phone in a trouser pocket after each foot
            strike of that leg (the phone is held by fabric over soft tissue, not bolted to the
            thigh); ``jolt_scale``: how loose the pocket is (a factor on the placement's
            ``jolt_rad``).
        pocket_flex_share: share of the hip's flexion swing that a phone in a front trouser
            pocket turns through: the pocket bag hangs from the waistband over the hip crease,
            so its top moves with the pelvis and its bottom with the thigh.
    """

    height_m: float = 1.75
    cadence_hz: float = 1.9
    step_length_m: float = 0.7
    run_cadence_hz: float = 2.8
    run_speed_mps: float = 3.0
    bob_m: float = 0.012
    run_contact_fraction: float = 0.66
    sway_m: float = 0.022
    surge_m: float = 0.008
    pelvis_yaw_rad: float = 0.08
    pelvis_roll_rad: float = 0.06
    arm_swing_rad: float = 0.3
    impact_mps2: float = 4.5
    heel_strike_mps2: float = 9.0
    heel_strike_hz: float = 15.0
    speed_drift: float = 0.04
    weave_radps: float = 0.05
    fidget_rad: float = 0.04
    stride_cv: float = 0.02
    sway_cv: float = 0.12
    impact_cv: float = 0.12
    tremor_radps: float = 0.01
    tremor_hz: float = 10.0
    jolt_hz: float = 6.0
    jolt_scale: float = 1.0
    pocket_flex_share: float = 1.0

    @property
    def preferred_speed(self) -> float:
        return self.cadence_hz * self.step_length_m

    @classmethod
    def draw(cls, rng: np.random.Generator, **overrides) -> WalkerParams:
        """A random person: every gait statistic drawn from the ranges in DESIGN.md."""
        height = rng.uniform(1.55, 1.95)
        values = {
            "height_m": height,
            "cadence_hz": rng.uniform(1.7, 2.1),
            "step_length_m": float(np.clip(rng.uniform(0.6, 0.8) * (0.9 + 0.1 * height / 1.75), 0.6, 0.8)),
            "run_cadence_hz": rng.uniform(2.75, 3.0),
            "run_speed_mps": rng.uniform(2.5, 3.5),
            "bob_m": rng.uniform(0.010, 0.015),
            "run_contact_fraction": rng.uniform(0.6, 0.72),
            "sway_m": rng.uniform(0.015, 0.03),
            "surge_m": rng.uniform(0.005, 0.012),
            "pelvis_yaw_rad": rng.uniform(0.05, 0.11),
            "pelvis_roll_rad": rng.uniform(0.04, 0.08),
            "arm_swing_rad": rng.uniform(0.22, 0.4),
            "impact_mps2": rng.uniform(3.5, 5.5),
            "heel_strike_mps2": rng.uniform(6.0, 12.0),
            "heel_strike_hz": rng.uniform(9.0, 14.0),
            "fidget_rad": rng.uniform(0.02, 0.06),
            "stride_cv": rng.uniform(0.015, 0.03),
            "sway_cv": rng.uniform(0.1, 0.2),
            "impact_cv": rng.uniform(0.08, 0.15),
            "tremor_radps": rng.uniform(0.005, 0.02),
            "tremor_hz": rng.uniform(8.0, 12.0),
            "jolt_hz": rng.uniform(4.5, 7.5),
            "jolt_scale": rng.uniform(0.6, 1.4),
            "pocket_flex_share": rng.uniform(0.45, 0.85),
        }
        values.update(overrides)
        return cls.from_dict(values)

    @classmethod
    def from_dict(cls, values: dict) -> WalkerParams:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(values) - names
        if unknown:
            raise ConfigError(f"options.walker: unknown field(s) {sorted(unknown)}; expected {sorted(names)}")
        p = cls(**{k: float(v) for k, v in values.items()})
        if not 0.5 <= p.cadence_hz <= 4.0 or not 0.2 <= p.step_length_m <= 1.5:
            raise ConfigError(f"options.walker: cadence {p.cadence_hz} steps/s or step length {p.step_length_m} m out of range")
        return p


@dataclass(frozen=True)
class Command:
    """What the walker is asked to do: forward speed (m/s), turn rate (rad/s, left positive),
    and whether to run."""

    speed: float = 0.0
    turn_rate: float = 0.0
    running: bool = False


MAX_SPEED_MPS = 6.0
MAX_TURN_RADPS = 3.0
STAND_SPEED_MPS = 0.05
"""Below this commanded speed the gait fades out (standing still)."""
STEP_ACTIVITY = 0.25
"""Gait activity above which a foot contact is reported as a step event."""
HEEL_SIGMA_S = 0.04
"""Gaussian width of the heel-strike ringing (s): 2-3 visible cycles at 10-16 Hz."""
IMPACT_SIGMA_S = 0.045
"""Gaussian width of the heel-strike impact dip (s)."""
JOLT_SIGMA_S = 0.035
"""Gaussian width of a pocket phone's rocking after a foot strike (s): about one cycle at
4.5-7.5 Hz, so its rate spreads over 3-20 Hz as real pocket recordings' gyros do."""
JOLT_SIDE = {"front_pocket": 0, "back_pocket": 0}
"""Slots in a pocket over one leg's soft tissue (the right thigh, the right buttock; side 0 is the
right leg): the jolt follows that leg's foot strike at full strength, the other leg's at
``JOLT_CONTRA``."""
JOLT_CONTRA = 0.3
"""Share of the other leg's foot strike that reaches a pocket through the pelvis."""
FIDGET_JOINTS = {"hip_flex_r": 1.0, "hip_abd_r": 0.5, "hip_flex_l": 1.0, "hip_abd_l": 0.5, "root_yaw": 0.5,
                 "root_roll": 0.3, "spine_twist": 0.5, "shoulder_flex_r": 1.0, "elbow_r": 1.0}
"""Joints a standing person moves, with their share of ``fidget_rad``."""
WOBBLE_STANDING = 0.15
"""Share of the phone-to-slot wobble left while standing (it is driven by the gait)."""
PELVIS_RING_FRACTION = 0.15
"""Share of the legs' heel-strike ringing that reaches the pelvis (soft tissue and joints damp it)."""
PELVIS_PITCH_RING = 0.6
"""Pelvis pitch ringing per radian of leg ringing (the pelvis rocks on the striking hip)."""
SPINE_RING_ABSORPTION = 0.8
"""Share of the pelvis' pitch ringing that the spine cancels before it reaches the chest."""
RING_LEVER_M = 0.4
"""Lever arm that turns the linear ringing amplitude into the legs' angular ringing."""
RUN_CADENCE_SPEED_EXPONENT = 0.1
"""Running cadence ~ speed ** this (Cavanagh & Kram 1989: stride rate rises only a few % from
jogging to moderate running; step length takes up the speed)."""
RUN_MIN_ACTIVITY = 0.9
"""A runner's gait amplitude (joint excursions, arm pump) does not shrink with a slower pace the
way a walker's steps do: running activity is at least this."""
RUN_GRF_HARMONICS = 8
"""Fourier terms of the running vertical force profile (to ~23 Hz at 2.9 steps/s)."""
RUN_ARM_SWING_RAD = 0.35
"""Shoulder flexion amplitude of the running arm pump (about +-20 deg about the shoulder with
the elbow near 90 deg at jogging speeds; cf. Hinrichs 1987, Int J Sport Biomech 3:242, and
Pontzer et al. 2009, J Exp Biol 212:523, where the arm swing of running is of that order)."""
TREMOR_JOINTS = ("rz", "ry", "rx")
"""Phone-to-hand rotations that physiological tremor shakes."""
PULSE_SPAN_S = 2.0 * PULSE_HALF_SPAN * max(HEEL_SIGMA_S, IMPACT_SIGMA_S)

# filter corners (rad/s): how fast each command is followed
OMEGA = {"speed": 3.0, "turn": 6.0, "cadence": 3.0, "activity": 4.0, "run": 2.5, "arm": 4.0, "slot": 5.0,
         "amp": 4.0, "drift": 0.3, "weave": 1.0, "fidget": 2.0 * np.pi * 1.2,
         "sway_var": 2.0 * np.pi * 0.5, "impact_var": 2.0 * np.pi * 2.0, "tremor": 2.0 * np.pi * 1.5}


def running_vertical_coeffs(contact_fraction: float, cadence_hz: float, n: int = RUN_GRF_HARMONICS) -> np.ndarray:
    """Fourier coefficients ``[c0, a1, b1, ...]`` (m) of the running body's vertical displacement
    over one step (phase 0 at foot contact), from the spring-mass model's force (Morin et al. 2005):
    vertical ground reaction force ``F = F_max sin(pi tau / t_c)`` during contact, 0 in flight,
    ``F_max / (m g) = pi / (2 contact_fraction)`` so that the mean force over a step is the
    weight. The vertical acceleration ``g (F / (m g) - 1)`` is integrated twice per harmonic at
    step frequency ``cadence_hz``; the specific force of the body then peaks at ``F_max / m``."""
    grid = np.linspace(0.0, 1.0, 1024, endpoint=False)
    d = float(contact_fraction)
    force = np.where(grid < d, np.pi / (2.0 * d) * np.sin(np.pi * np.minimum(grid, d) / d), 0.0)
    acc = 9.81 * (force - force.mean())
    spec = np.fft.rfft(acc) / grid.size
    w = 2.0 * np.pi * float(cadence_hz)
    out = [0.0]
    for h in range(1, n + 1):
        out += [-2.0 * spec[h].real / (h * w) ** 2, 2.0 * spec[h].imag / (h * w) ** 2]
    return np.array(out)


@dataclass
class Chunk:
    """The walker's output for ``n`` physics steps."""

    t: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    qacc: np.ndarray
    heading: Jet  # path heading (rad): the body target's yaw
    phase: np.ndarray  # stride phase phi (rad)
    activity: np.ndarray  # 0 standing .. 1 full gait
    slot_from: np.ndarray  # (n,) int index into SLOTS
    slot_to: np.ndarray
    blend: Jet  # 0 at slot_from .. 1 at slot_to
    move: np.ndarray  # (n,) start time of the phone move the sample belongs to (-inf: none yet)
    placement: np.ndarray  # (n,) int placement code
    steps: list  # [(t, side)] foot contacts (side 0 right, 1 left) while walking


class Walker:
    """Incremental kinematic walker on a :class:`Humanoid`."""

    def __init__(self, params: WalkerParams, rng: np.random.Generator, physics_rate_hz: float = 400.0,
                 placement: str = "front_pocket", heading0: float = 0.0, position0=(0.0, 0.0)):
        self.params = params
        self.rng = rng
        self.dt = 1.0 / float(physics_rate_hz)
        self.humanoid = Humanoid(params.height_m)
        self.scale = params.height_m / 1.75
        self._build_channels()
        self._offsets = self._slot_offsets()
        first = plc.get(placement)
        self.placement = first.name
        # placement last used in each slot: an idle slot keeps that phone offset, so the slot
        # the phone is leaving does not turn it mid-move toward some other placement's offset
        self._slot_placement = {slot: self._idle_placement(slot) for slot in SLOTS}
        self._slot_placement[first.slot] = first.name
        self._slot_from = self._slot_to = SLOTS.index(first.slot)
        self._blend_t0, self._blend_dur = -np.inf, 1.0
        self._from_placement = first.name
        self._queue: list[tuple[str, float]] = []
        self.lift = LiftState()
        """Continuity of the phone-move orientation blend across replays of consecutive chunks."""
        self.t = 0.0
        self.k = 0
        self._p = np.array(position0, dtype=float)
        self._v = np.zeros(2)
        self._a = np.zeros(2)
        self._heading0 = float(heading0)
        self._onsets: list[tuple[float, int, float, np.ndarray]] = []  # (t, side, amplitude m/s^2, jolt axis)
        self._jolt_rng = rng.spawn(1)[0]
        """Axes of the pocket jolts: a child stream, so that the walker's own draws are unchanged."""
        self._phase_prev = 0.0
        targets = self._targets(Command(), first.name)
        self.filter.state[:, 1] = targets
        self.filter.state[self._noise, 1] = 0.0
        self.filter.state[self.ch["cadence"], 1] = params.cadence_hz

    # ---- channels -------------------------------------------------------------------------
    def _build_channels(self):
        names: list[tuple[str, float]] = [
            ("speed", OMEGA["speed"]), ("turn", OMEGA["turn"]), ("cadence", OMEGA["cadence"]),
            ("activity", OMEGA["activity"]), ("run", OMEGA["run"]),
        ]
        names += [(f"arm_r_{k}", OMEGA["arm"]) for k in ("flex", "abd", "elbow", "swing", "eswing")]
        names += [(f"arm_l_{k}", OMEGA["arm"]) for k in ("flex", "elbow", "swing")]
        for slot in SLOTS:
            names += [(f"{slot}_off_{j}", OMEGA["slot"]) for j in SLOT_JOINTS]
            names += [(f"{slot}_{k}", OMEGA["amp"]) for k in ("wrot", "wpos", "rocky", "rockx", "ring", "jolt")]
        noise = [("drift", OMEGA["drift"]), ("weave", OMEGA["weave"])]
        noise += [(f"fidget_{k}", OMEGA["fidget"]) for k in FIDGET_JOINTS]
        noise += [("sway_var", OMEGA["sway_var"]), ("impact_var", OMEGA["impact_var"])]
        noise += [(f"tremor_{j}_{k}", OMEGA["tremor"]) for j in TREMOR_JOINTS for k in ("c", "s")]
        for slot in SLOTS:
            hz = {"hand": 1.5, "front_pocket": 2.5, "back_pocket": 2.5, "torso_back": 2.0}[slot]
            noise += [(f"{slot}_wob_{j}", 2.0 * np.pi * hz) for j in SLOT_JOINTS]
        self.ch = {name: i for i, (name, _) in enumerate(names + noise)}
        omegas = np.array([w for _, w in names + noise])
        self._noise = np.arange(len(names), len(names) + len(noise))
        # input std that gives unit output variance for held white noise: var = s^2 dt 3 omega / 16
        self._noise_std = 1.0 / np.sqrt(self.dt * 3.0 * omegas[self._noise] / 16.0)
        self.filter = SmoothFilter(omegas, self.dt)
        # held white noise on the cadence input that gives the cadence channel unit output variance
        self._cadence_noise_std = 1.0 / np.sqrt(self.dt * 3.0 * OMEGA["cadence"] / 16.0)
        self._run_z = running_vertical_coeffs(self.params.run_contact_fraction, self.params.run_cadence_hz)

    def _slot_offsets(self) -> dict[str, np.ndarray]:
        """Phone-to-slot joint values that put each placement's phone in its nominal orientation."""
        h = self.humanoid
        out = {}
        for name, p in plc.PLACEMENTS.items():
            q = np.zeros(h.nq)
            arm = p.arm or (plc.RUNNING_ARM if p.running else plc.NATURAL_ARM)
            q[h.qindex("root_z")] = 0.95 * self.scale
            q[h.qindex("shoulder_flex_r")] = arm.shoulder_flex
            q[h.qindex("shoulder_abd_r")] = arm.shoulder_abd
            q[h.qindex("elbow_r")] = arm.elbow
            _, R_slot = h.site_pose(q, f"phone_{p.slot}")
            R_off = R_slot.T @ p.orientation
            rz, ry, rx = Rotation.from_matrix(R_off).as_euler("ZYX")
            out[name] = np.array(list(p.offset_m) + [rz, ry, rx])
        return out

    def _targets(self, cmd: Command, placement: str) -> np.ndarray:
        """Filter targets for a command and placement (noise channels get 0)."""
        p, pl = self.params, plc.get(placement)
        running = bool(cmd.running or pl.running)
        speed = float(np.clip(cmd.speed, 0.0, MAX_SPEED_MPS)) * (1.0 if running else pl.speed_factor)
        u = np.zeros(len(self.ch))
        c = self.ch
        u[c["speed"]] = speed
        u[c["turn"]] = float(np.clip(cmd.turn_rate, -MAX_TURN_RADPS, MAX_TURN_RADPS))
        if running:
            cad = p.run_cadence_hz * (max(speed, 1.5) / p.run_speed_mps) ** RUN_CADENCE_SPEED_EXPONENT
            length_ratio = speed / cad / (p.run_speed_mps / p.run_cadence_hz)
        else:
            cad = pl.cadence_factor * p.cadence_hz * (max(speed, 0.3) / p.preferred_speed) ** 0.45
            length_ratio = speed / cad / p.step_length_m
        u[c["cadence"]] = cad
        go = np.clip((speed - STAND_SPEED_MPS) / 0.3, 0.0, 1.0)
        u[c["activity"]] = go * np.clip(length_ratio, RUN_MIN_ACTIVITY if running else 0.3, 1.4)
        u[c["run"]] = 1.0 if running else 0.0
        arm = pl.arm if (pl.arm is not None and pl.slot == "hand") else (plc.RUNNING_ARM if running else plc.NATURAL_ARM)
        for k, v in zip(("flex", "abd", "elbow", "swing", "eswing"),
                        (arm.shoulder_flex, arm.shoulder_abd, arm.elbow, arm.swing, arm.elbow_swing)):
            u[c[f"arm_r_{k}"]] = v
        left = plc.RUNNING_ARM if running else plc.NATURAL_ARM
        u[c["arm_l_flex"]], u[c["arm_l_elbow"]], u[c["arm_l_swing"]] = left.shoulder_flex, left.elbow, left.swing
        for slot in SLOTS:
            # the slot in use takes its placement's offset; idle slots keep their last target
            name = placement if pl.slot == slot else self._slot_placement[slot]
            q = plc.get(name)
            chans = [c[f"{slot}_off_{j}"] for j in SLOT_JOINTS]
            target = self._offsets[name].copy()
            # hinge targets modulo 2 pi nearest the current angle: a change of grip turns the
            # phone the short way, not a needless extra turn in the hand
            now = self.filter.state[chans[3:], 1]
            target[3:] = now + np.angle(np.exp(1j * (target[3:] - now)))
            u[chans] = target
            u[c[f"{slot}_wrot"]], u[c[f"{slot}_wpos"]] = q.wobble_rot_rad, q.wobble_pos_m
            u[c[f"{slot}_rocky"]], u[c[f"{slot}_rockx"]] = q.gait_rock_rad
            u[c[f"{slot}_ring"]] = q.ring_gain
            u[c[f"{slot}_jolt"]] = q.jolt_rad
        return u

    @staticmethod
    def _idle_placement(slot: str) -> str:
        for name, p in plc.PLACEMENTS.items():
            if p.slot == slot:
                return name
        raise KeyError(slot)

    # ---- placement changes -----------------------------------------------------------------
    def request_placement(self, name: str, duration: float = 1.5):
        """Move the phone to ``name`` starting now, over ``duration`` s (queued if a move is running)."""
        plc.get(name)
        self._queue.append((plc.get(name).name, float(duration)))

    def _start_queued(self):
        if not self._queue or self.t < self._blend_t0 + self._blend_dur:
            return
        name, duration = self._queue.pop(0)
        new, old = plc.get(name), plc.get(self.placement)
        self._from_placement = self.placement
        self.placement = name
        self._slot_placement[new.slot] = name
        if new.slot != old.slot:
            self._slot_from, self._slot_to = SLOTS.index(old.slot), SLOTS.index(new.slot)
            self._blend_t0, self._blend_dur = self.t, duration
            # the idle destination slot jumps to its offset while its weight is still zero
            for j, v in zip(SLOT_JOINTS, self._offsets[name]):
                i = self.ch[f"{new.slot}_off_{j}"]
                self.filter.state[i, 1:] = [v, 0.0, 0.0]

    # ---- stepping --------------------------------------------------------------------------
    def advance(self, n: int, cmd: Command) -> Chunk:
        """The next ``n`` physics steps under ``cmd`` (held over the chunk)."""
        self._start_queued()
        p, c, h = self.params, self.ch, self.humanoid
        t = self.t + self.dt * np.arange(1, n + 1)
        u = np.repeat(self._targets(cmd, self.placement)[None, :], n, axis=0)
        w = self.rng.standard_normal((n, self._noise.size + 1))
        u[:, self._noise] = w[:, :-1] * self._noise_std
        # stride-to-stride variability: the cadence wanders by stride_cv (relative), exactly
        # integrated into the phase because it passes through the cadence channel itself
        u[:, c["cadence"]] *= 1.0 + p.stride_cv * self._cadence_noise_std * w[:, -1]
        states = self.filter.run(u)
        y = SmoothFilter.jet(states)
        col = lambda name: y[:, c[name]]

        # phase and heading come from the integral state, exactly consistent with their rates
        phi = Jet(np.pi * states[:, c["cadence"], 0], np.pi * col("cadence").x, np.pi * col("cadence").d)
        turn, weave = col("turn"), col("weave") * p.weave_radps
        psi = Jet(self._heading0 + states[:, c["turn"], 0] + p.weave_radps * states[:, c["weave"], 0],
                  turn.x + weave.x, turn.d + weave.d)
        a = col("activity")
        run = col("run")
        walk = 1.0 - run
        speed = col("speed") * (1.0 + col("drift") * p.speed_drift)

        # planar path: integrate v (cos psi, sin psi) with the 4th-order corrected trapezoid
        cs, sn = psi.cos(), psi.sin()
        vx, vy = speed * cs, speed * sn
        vel = np.stack([vx.x, vy.x], axis=1)
        acc = np.stack([vx.d, vy.d], axis=1)
        v_prev = np.vstack([self._v, vel[:-1]])
        a_prev = np.vstack([self._a, acc[:-1]])
        incr = self.dt * 0.5 * (v_prev + vel) + self.dt**2 / 12.0 * (a_prev - acc)
        pos = self._p + np.cumsum(incr, axis=0)
        self._p, self._v, self._a = pos[-1].copy(), vel[-1].copy(), acc[-1].copy()

        steps = self._detect_steps(t, phi.x, a.x, run.x, col("impact_var").x)
        onsets = np.array([o[0] for o in self._onsets])
        amps = np.array([o[2] for o in self._onsets])
        ring = gabor_pulses(t, onsets, amps, p.heel_strike_hz, HEEL_SIGMA_S) * (1.0 / (2.0 * np.pi * p.heel_strike_hz) ** 2)
        impact = gabor_pulses(t, onsets, amps * (p.impact_mps2 / p.heel_strike_mps2), 0.0, IMPACT_SIGMA_S, np.pi / 2)
        impact = impact * (-(IMPACT_SIGMA_S**2))
        jolts = self._jolt_pulses(t, onsets, amps)
        heel = impact + ring * PELVIS_RING_FRACTION
        heel_r = self._side_pulses(t, 0)
        heel_l = self._side_pulses(t, 1)
        self._onsets = [o for o in self._onsets if o[0] > t[-1] - PULSE_SPAN_S]

        surge = a * (phi * 2.0 - 0.3).sin() * p.surge_m * self.scale + impact * 0.4
        sway = a * phi.sin() * (-p.sway_m * self.scale) * (walk + run * 0.5) * (1.0 + col("sway_var") * p.sway_cv)
        q: dict[str, Jet] = {}
        q["root_x"] = Jet(pos[:, 0], vel[:, 0], acc[:, 0]) + cs * surge - sn * sway
        q["root_y"] = Jet(pos[:, 1], vel[:, 1], acc[:, 1]) + sn * surge + cs * sway
        bob = walk * ((phi - 0.15) * 2.0).cos() * (-p.bob_m)
        # spring-mass vertical motion, contact at phase 0; the coefficients were integrated at the
        # nominal running cadence f0: (f0 / f)^2 keeps the force profile at the actual cadence f
        cad = col("cadence")
        f0 = self.params.run_cadence_hz
        inv2 = Jet(f0**2 / cad.x**2, -2.0 * f0**2 * cad.d / cad.x**3,
                   f0**2 * (6.0 * cad.d**2 / cad.x**4 - 2.0 * cad.dd / cad.x**3))
        run_z = run * harmonic(phi * 2.0, self._run_z) * inv2
        q["root_z"] = (a * bob - a * run * 0.04 + 0.95) * self.scale + a * run_z + heel
        q["root_yaw"] = psi + a * phi.cos() * p.pelvis_yaw_rad
        q["root_pitch"] = 0.03 + a * run * 0.12 + a * (phi * 2.0).cos() * 0.02 + (heel_r + heel_l) * PELVIS_PITCH_RING
        q["root_roll"] = a * phi.sin() * p.pelvis_roll_rad
        q["spine_twist"] = a * phi.cos() * (-1.2 * p.pelvis_yaw_rad)
        # the spine takes up most of the pelvis' heel-strike ringing: the upper body rings less
        q["spine_lean"] = a * (phi * 2.0).cos() * (-0.015) - (heel_r + heel_l) * (PELVIS_PITCH_RING * SPINE_RING_ABSORPTION)
        for side, sphi, hs in (("r", phi, heel_r), ("l", phi + np.pi, heel_l)):
            def g(name, sphi=sphi):
                return walk * harmonic(sphi, GAIT_COEFFS["walk_" + name]) + run * harmonic(sphi, GAIT_COEFFS["run_" + name])

            q[f"hip_flex_{side}"] = a * g("hip") - hs
            if side == "r":
                # the swing of the hip about its mean flexion, which a front-pocket phone follows in part
                hip_swing_r = q["hip_flex_r"] - a * (walk * float(GAIT_COEFFS["walk_hip"][0]) + run * float(GAIT_COEFFS["run_hip"][0]))
            q[f"knee_{side}"] = a * g("knee") + hs
            q[f"ankle_{side}"] = a * g("ankle")
            q[f"hip_abd_{side}"] = a * sphi.sin() * 0.04
        arm_amp = walk * p.arm_swing_rad + run * RUN_ARM_SWING_RAD
        q["shoulder_flex_r"] = col("arm_r_flex") + a * arm_amp * col("arm_r_swing") * (phi - 0.2).cos() * -1.0
        q["shoulder_abd_r"] = col("arm_r_abd")
        q["elbow_r"] = col("arm_r_elbow") + a * col("arm_r_eswing") * (phi - 0.6).cos() * (-0.15)
        q["shoulder_flex_l"] = col("arm_l_flex") + a * arm_amp * col("arm_l_swing") * (phi - 0.2).cos()
        q["shoulder_abd_l"] = Jet.const(0.05, (n,))
        q["elbow_l"] = col("arm_l_elbow") + a * (phi - 0.6).cos() * 0.15
        still = a * (1.0 - WOBBLE_STANDING) + WOBBLE_STANDING
        for slot in SLOTS:
            wrot, wpos = col(f"{slot}_wrot") * still, col(f"{slot}_wpos") * still
            rocky, rockx = col(f"{slot}_rocky"), col(f"{slot}_rockx")
            for j in SLOT_JOINTS:
                amp = wpos if j.startswith("p") else wrot
                val = col(f"{slot}_off_{j}") + amp * col(f"{slot}_wob_{j}")
                if j == "ry":
                    val = val + a * rocky * (phi - 0.4).sin()
                elif j == "rx":
                    val = val + a * rockx * (phi * 2.0).sin()
                elif j == "pz":
                    val = val + col(f"{slot}_ring") * ring
                if slot == "front_pocket" and j == "rx":
                    # the slot's x hinge turns about the thigh's -y axis, the hip's flexion axis
                    val = val - hip_swing_r * (1.0 - p.pocket_flex_share)
                if slot in jolts and j in jolts[slot]:
                    val = val + col(f"{slot}_jolt") * jolts[slot][j] * p.jolt_scale
                q[f"{slot}_{j}"] = val

        standing = (1.0 - a) * p.fidget_rad
        for joint, share in FIDGET_JOINTS.items():
            q[joint] = q[joint] + standing * col(f"fidget_{joint}") * share
        # physiological tremor of the hand holding the phone: narrow-band noise at tremor_hz
        # (two quadrature carriers, each amplitude-modulated by a slow noise), RMS rate tremor_radps
        carrier = Jet(2.0 * np.pi * p.tremor_hz * t, np.full(n, 2.0 * np.pi * p.tremor_hz), np.zeros(n))
        amp = p.tremor_radps / (2.0 * np.pi * p.tremor_hz) / np.sqrt(len(TREMOR_JOINTS))
        for j in TREMOR_JOINTS:
            trem = col(f"tremor_{j}_c") * carrier.cos() + col(f"tremor_{j}_s") * carrier.sin()
            q[f"hand_{j}"] = q[f"hand_{j}"] + trem * amp

        qpos, qvel, qacc = np.zeros((n, h.nq)), np.zeros((n, h.nq)), np.zeros((n, h.nq))
        for name, jet in q.items():
            i = h.qindex(name)
            qpos[:, i], qvel[:, i], qacc[:, i] = jet.x, jet.d, jet.dd

        blend = smoothstep5(t - self._blend_t0, self._blend_dur)
        placement = np.full(n, plc.PLACEMENT_CODES[self.placement])
        if np.isfinite(self._blend_t0):
            before = blend.x < 0.5
            placement[before] = plc.PLACEMENT_CODES[self._from_placement]
        slot_from = np.full(n, self._slot_from)
        slot_to = np.full(n, self._slot_to)
        move = np.full(n, self._blend_t0)
        self.t = float(t[-1])
        self.k += n
        if self.t >= self._blend_t0 + self._blend_dur:
            self._slot_from = self._slot_to
        return Chunk(t=t, qpos=qpos, qvel=qvel, qacc=qacc, heading=psi, phase=phi.x, activity=a.x,
                     slot_from=slot_from, slot_to=slot_to, blend=blend, move=move, placement=placement,
                     steps=steps)

    def _detect_steps(self, t, phi, activity, run, impact_var) -> list:
        """Foot contacts where the stride phase crosses a multiple of pi (right at even, left at odd)."""
        prev = np.concatenate([[self._phase_prev], phi[:-1]])
        k_prev, k_now = np.floor(prev / np.pi), np.floor(phi / np.pi)
        steps = []
        for i in np.flatnonzero(k_now > k_prev):
            frac = (k_now[i] * np.pi - prev[i]) / (phi[i] - prev[i])
            t0 = t[i] - self.dt * (1.0 - frac)
            side = int(k_now[i]) % 2
            amp = self.params.heel_strike_mps2 * activity[i] * (1.0 + 2.0 * run[i])
            amp *= max(0.0, 1.0 + self.params.impact_cv * impact_var[i])
            self._onsets.append((t0, side, amp, self._jolt_rng.standard_normal(3) / np.sqrt(3.0)))
            if activity[i] > STEP_ACTIVITY:
                steps.append((float(t0), side))
        self._phase_prev = float(phi[-1])
        return steps

    def _jolt_pulses(self, t, onsets: np.ndarray, amps: np.ndarray) -> dict[str, dict[str, Jet]]:
        """Rotation of a pocket phone relative to its slot (rad, per unit ``jolt_rad``): after each
        foot strike it rocks about a random axis (unit RMS over the three), at ``jolt_hz``, scaled
        with the strike's strength relative to a nominal walking one (running strikes are three
        times that, as the ringing). ``onsets``, ``amps``: the times and strengths of
        ``self._onsets``, as :meth:`advance` has them."""
        if not self._onsets:
            return {}
        p = self.params
        sides = np.array([o[1] for o in self._onsets])
        strength = amps / p.heel_strike_mps2
        axes = np.array([o[3] for o in self._onsets])
        out = {}
        for slot, side in JOLT_SIDE.items():
            amp = strength * np.where(sides == side, 1.0, JOLT_CONTRA)
            out[slot] = {j: gabor_pulses(t, onsets, amp * axes[:, k], p.jolt_hz, JOLT_SIGMA_S)
                         for k, j in enumerate(("rz", "ry", "rx"))}
        return out

    def _side_pulses(self, t, side) -> Jet:
        """Rotational heel-strike ringing of one leg (rad): the linear ringing divided by the
        ``RING_LEVER_M`` lever arm, so a point that far from the knee rings at ``heel_strike_mps2``."""
        on = [o for o in self._onsets if o[1] == side]
        if not on:
            return Jet.const(0.0, t.shape)
        w = 2.0 * np.pi * self.params.heel_strike_hz
        return gabor_pulses(t, np.array([o[0] for o in on]), np.array([o[2] for o in on]) / w**2 / RING_LEVER_M,
                            self.params.heel_strike_hz, HEEL_SIGMA_S)
