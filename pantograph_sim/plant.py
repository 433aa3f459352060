"""The real plant: the full closed-chain pantograph simulated in PyBullet (the paper's MSC-ADAMS model).

Controllers see only :meth:`Plant.measure`; the rest is for tests, studies and diagnostics. The world:
:mod:`pantograph_sim.bullet`; the choices and checks: ``docs/real_plant.md``.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet

from pantograph_control.core.schema import require_positive
from pantograph_control.core.settings import Geometry, Rates, require_payload_kg
from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.mechanism import MechanismSettings, PlantSettings
from pantograph_sim.bullet import CLOSURE_LINKS, Client, build_world, joint_positions, rotate, wrap
from pantograph_sim.urdf import JOINTS

__all__ = ["Plant", "PlantDivergedError", "flush_tiny"]

#: Reported values smaller than this in magnitude are reported as exactly 0.0.
FLUSH_BELOW = 1e-300

#: The loop closure is measured every this many control periods (and at the first after a reset) [-].
CLOSURE_CHECK_PERIODS = 10


class PlantDivergedError(ValueError):
    """The simulation left its valid range (NaN, loop closure opened, or outside the workspace);
    :meth:`Plant.reset` before stepping again."""


def flush_tiny(values) -> list[float]:
    """``values`` as floats, entries below :data:`FLUSH_BELOW` in magnitude set to 0.0 (subnormals at rest)."""
    return [0.0 if abs(v) < FLUSH_BELOW else float(v) for v in values]


def _force_list(force) -> list[float]:
    """``force`` as 3 finite floats [N] (None means zero); ValueError otherwise."""
    if force is None:
        return [0.0, 0.0, 0.0]
    try:
        values = [float(v) for v in force]
    except (TypeError, ValueError):
        values = None
    if values is None or len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise ValueError(f"force must be 3 finite numbers [N], got {force!r}")
    return values


class Plant:
    """The closed-chain pantograph in its own PyBullet physics client (several may coexist).

    ``settings`` (a Settings) gives ``geometry``, ``mechanism``, ``plant``, ``rates`` and ``payload_kg``
    [kg] unless they are given explicitly (defaults when both are absent); ``gui``: a PyBullet GUI.
    Use :meth:`close` or a ``with`` block to free the client.
    """

    def __init__(self, settings=None, *, geometry: Geometry | None = None, mechanism: MechanismSettings | None = None,
                 plant: PlantSettings | None = None, rates: Rates | None = None, payload_kg: float | None = None,
                 gui: bool = False):
        def pick(explicit, name, default):
            value = getattr(settings, name, None) if explicit is None else explicit
            return default() if value is None else value

        self.geometry: Geometry = pick(geometry, "geometry", Geometry)
        self.mechanism: MechanismSettings = pick(mechanism, "mechanism", MechanismSettings)
        self.settings: PlantSettings = pick(plant, "plant", PlantSettings)
        self.rates: Rates = pick(rates, "rates", Rates)
        payload_kg = pick(payload_kg, "payload_kg", float)
        self.kinematics = PantographKinematics(self.geometry)
        self.substeps = self.rates.physics_substeps
        self.physics_dt_s = 1.0 / self.rates.physics_hz
        self.control_period_s = self.rates.control_period_s

        self._p = Client(pybullet.GUI if gui else pybullet.DIRECT)
        self._closed = False
        try:
            w = self._world = build_world(self._p, self.geometry, self.mechanism, self.settings,
                                          self.physics_dt_s, gui)
        except Exception:
            self.close()
            raise
        self.body, self.link_index, self.constraints, self._sliders = w.body, w.link_index, w.constraints, w.sliders
        self._noise_std_m = math.sqrt(self.settings.noise_variance_m2)
        self._brake_limit_N: float | None = None  # holding brake: None = released
        self.brake_force_applied_N = np.zeros(3)
        self.set_payload(payload_kg)
        self.reset(self._home())

    def _home(self) -> np.ndarray:
        # The trajectories' home (Table 2 start), else half-way between the plane-angle margin and the reach.
        home = np.array([0.1487, 0.0031, 0.0])
        if self.kinematics.in_workspace(home):
            return home
        g = self.geometry
        return np.array([0.5 * (g.min_plane_radius_m + 2.0 * g.max_reach_ratio * g.a_m), 0.0, 0.0])

    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        if not self._closed:
            self._closed = True
            try:
                self._p.disconnect()
            except pybullet.error:
                pass

    def __enter__(self) -> "Plant":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    @property
    def payload_kg(self) -> float:
        """Payload carried by the platform at E [kg]."""
        return self._payload_kg

    def set_payload(self, kg: float) -> None:
        """Set the payload at E [kg], 0 to 4, from the next step: a point mass at the platform's centre of mass."""
        kg = require_payload_kg(kg)
        self._p.changeDynamics(self.body, self._world.platform, mass=self.mechanism.platform_E_kg + kg)
        self._payload_kg = kg

    @property
    def braked(self) -> bool:
        """True while the holding brake is engaged (:meth:`engage_brake`)."""
        return self._brake_limit_N is not None

    def engage_brake(self, max_force_N: float | None = None) -> None:
        """Engage the holding brake: drives off, each slider a velocity motor to rest of at most
        ``max_force_N`` [N] (default ``plant.brake_force_N``); time keeps running (docs/reliability.md)."""
        limit = self.settings.brake_force_N if max_force_N is None else require_positive(
            "brake max_force_N", max_force_N)
        self._p.setJointMotorControlArray(self.body, self._sliders, pybullet.VELOCITY_CONTROL,
                                          targetVelocities=[0.0] * 3, forces=[limit] * 3)
        self._brake_limit_N = float(limit)

    def release_brake(self) -> None:
        """Release the holding brake (idempotent); the first physics step after it takes the new force whole."""
        if self._brake_limit_N is None:
            return
        self._p.setJointMotorControlArray(self.body, self._sliders, pybullet.VELOCITY_CONTROL,
                                          forces=[0.0] * 3)
        self._brake_limit_N = None
        self._previous_force = None
        self.brake_force_applied_N = np.zeros(3)

    def reset(self, q, qd=None) -> None:
        """Put the mechanism at slider positions ``q`` [m] and velocities ``qd`` [m/s], the loops closed.

        Passive joint rates by central differences along ``qd``. Time restarts at 0, the noise is
        re-seeded; the brake keeps its state. WorkspaceError if ``q`` is outside the workspace.
        """
        q = self.kinematics.check_workspace(q, "reset position")
        qd = np.zeros(3) if qd is None else np.asarray(qd, dtype=float)
        if qd.shape != (3,) or not np.all(np.isfinite(qd)):
            raise ValueError(f"reset velocity must be 3 finite numbers [m/s], got {qd!r}")
        positions = joint_positions(self.kinematics, q)
        rates = dict.fromkeys(positions, 0.0)
        speed = float(np.linalg.norm(qd))
        if speed > 0.0:
            eps = 1e-6 / speed  # 1 um of travel each side: well inside the workspace margin
            plus = joint_positions(self.kinematics, q + eps * qd)
            minus = joint_positions(self.kinematics, q - eps * qd)
            rates = {k: wrap(plus[k] - minus[k]) / (2.0 * eps) for k in positions}
        for name, index in self._world.joint_index.items():
            self._p.resetJointState(self.body, index, positions[name], rates[name])
        self.time_s = 0.0
        self._force = [0.0, 0.0, 0.0]  # held over the last period [N]
        self._previous_force = None  # no force history: the first kick takes the new force whole
        states = self._p.getJointStates(self.body, self._sliders)
        self._q = [st[0] for st in states]  # slider state at the control instant, plain floats
        self._raw_velocity = [st[1] for st in states]
        self._velocity = self._raw_velocity
        self._end_effector = None  # E [m] at the current instant, read on demand
        self._until_closure_check = 1  # periods until the next closure check: the first period's
        self._rng = np.random.default_rng(self.settings.noise_seed)
        self._diverged: str | None = None

    def step(self, force=None) -> None:
        """Advance one control period holding the slider forces ``force`` [N] (x, y, z; None: zero).

        ValueError if ``force`` is not 3 finite numbers, or not zero while braked;
        :class:`PlantDivergedError` if the state left its valid range.
        """
        if self._diverged is not None:
            raise PlantDivergedError(f"plant diverged earlier ({self._diverged}); call reset() first")
        held = _force_list(force)  # plain floats from here on: numpy is slow at size 3
        if self._brake_limit_N is not None:
            if held != [0.0, 0.0, 0.0]:
                raise ValueError(f"the holding brake is engaged: no drive force, got {held} N "
                                 "(release_brake() first)")
            states = self._advance_one_period(None, None)  # drives off, the brake's velocity motors on
            self.brake_force_applied_N = np.array([st[3] for st in states])
            held = None
        else:
            first = held
            previous = self._previous_force
            if self.settings.staggered_correction and previous is not None:
                # PyBullet's semi-implicit kick straddles the control instant: the mean of the old and
                # new force puts the change exactly there (docs/real_plant.md).
                first = [0.5 * (previous[i] + held[i]) for i in range(3)]
            self._advance_one_period(first, held)
        self._previous_force = held
        self._force = [0.0, 0.0, 0.0] if held is None else flush_tiny(held)
        self._check()

    def _advance_one_period(self, first, held):
        """The physics substeps of one period: ``first`` [N] over the first, ``held`` over the others
        (None: no drive force). Updates the state at the control instant; returns the sliders' joint states.
        """
        p = self._p
        body, sliders = self.body, self._sliders
        n = self.substeps
        v_before = self._raw_velocity
        for i in range(n):
            if held is not None:
                # TORQUE_CONTROL forces are cleared after each stepSimulation: re-apply every substep.
                p.setJointMotorControlArray(body, sliders, pybullet.TORQUE_CONTROL,
                                            forces=first if i == 0 else held)
            p.stepSimulation()
            if i == n - 2:
                v_before = [st[1] for st in p.getJointStates(body, sliders)]
        states = p.getJointStates(body, sliders)  # the one read of the period: step, measure, check
        self._q = [st[0] for st in states]
        raw = self._raw_velocity = [st[1] for st in states]
        if self.settings.staggered_correction:
            # The leapfrog velocity is half a physics step old: extrapolate it to the control instant.
            self._velocity = [raw[i] + 0.5 * (raw[i] - v_before[i]) for i in range(3)]
        else:
            self._velocity = raw
        self._end_effector = None
        self.time_s += self.control_period_s
        return states

    def _check(self) -> None:
        """Raise :class:`PlantDivergedError` if the state is not finite, out of the workspace, or (every
        :data:`CLOSURE_CHECK_PERIODS` periods) the loops opened."""
        q, qd = self._q, self._velocity
        reason = None
        if not all(math.isfinite(v) for v in (*q, *qd)):
            reason = f"non-finite slider state q={q}, qd={qd}"
        else:
            self._until_closure_check -= 1
            error = 0.0
            if self._until_closure_check <= 0:
                self._until_closure_check = CLOSURE_CHECK_PERIODS
                error = self.closure_error_m()
            if not math.isfinite(error) or error > self.settings.max_closure_error_m:
                reason = (f"loop-closure error {error:.3e} m exceeds plant.max_closure_error_m "
                          f"{self.settings.max_closure_error_m:.3e} m")
            else:
                violation = self.kinematics.workspace_violation(q)
                if violation is not None:
                    reason = f"left the workspace at q={q}: {violation}"
        if reason is not None:
            self._diverged = f"t = {self.time_s:.6f} s: {reason}"
            raise PlantDivergedError(f"plant diverged at {self._diverged}")

    @property
    def last_force_N(self) -> np.ndarray:
        """The slider forces [N] held over the last period (zero after a reset and while braked)."""
        return np.array(self._force)

    def true_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free slider positions [m] and velocities [m/s] at the control instant."""
        return np.array(flush_tiny(self._q)), np.array(flush_tiny(self._velocity))

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """What the controller sees: slider positions [m] (noise of variance ``plant.noise_variance_m2``,
        as in the paper) and velocities [m/s]."""
        q, qd = self.true_state()
        if self._noise_std_m > 0.0:
            q = q + self._rng.normal(0.0, self._noise_std_m, 3)
        return q, qd

    def joint_state(self) -> dict[str, tuple[float, float]]:
        """Position and velocity of every tree joint, by name [m or rad, m/s or rad/s]."""
        states = self._p.getJointStates(self.body, self._world.all_joints)
        return {name: (s[0], s[1]) for name, s in zip(JOINTS, states)}

    def closure_error_m(self) -> float:
        """Largest gap [m] between the two bodies at a point-to-point closure (C or F)."""
        # One call for the four links (forward kinematics included: valid right after reset too).
        states = self._p.getLinkStates(self.body, self._world.closure_links, computeForwardKinematics=1)
        frames = dict(zip(CLOSURE_LINKS, states))
        gaps = []
        for _label, parent, at_parent, child, at_child in self._world.closures:
            sp, sc = frames[parent], frames[child]
            wp, wc = rotate(sp[5], at_parent), rotate(sc[5], at_child)
            gaps.append(math.sqrt(sum((sp[4][i] + wp[i] - sc[4][i] - wc[i]) ** 2 for i in range(3))))
        return max(gaps)

    def _link_frame(self, link: int) -> tuple[np.ndarray, tuple]:
        state = self._p.getLinkState(self.body, link, computeForwardKinematics=True)
        return np.array(state[4]), state[5]

    def end_effector(self) -> np.ndarray:
        """World position of E [m] (the platform's frame origin), read once per control period at most."""
        if self._end_effector is None:
            self._end_effector = flush_tiny(self._link_frame(self._world.platform)[0])
        return np.array(self._end_effector)

    def end_effector_tilt_rad(self) -> float:
        """Rotation angle [rad] of the platform away from its fixed (identity) orientation."""
        x, y, z, w = (float(v) for v in self._link_frame(self._world.platform)[1])
        # atan2 of the vector part: accurate for tiny angles, where acos(w) rounds to 0.
        return 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), abs(w))

    def mechanism_points(self) -> dict[str, np.ndarray]:
        """Simulated world positions [m] of A, B, C, D, E, F (from the tree's links)."""
        a, b = self.geometry.a_m, self.geometry.b_m

        def point(link_name, x):
            origin, orientation = self._link_frame(self.link_index[link_name])
            return origin + np.array(rotate(orientation, (x, 0.0, 0.0)))

        return {"A": point("link_ACD", 0.0), "B": point("link_BC", 0.0), "C": point("link_ACD", a),
                "D": point("link_ACD", a + b), "F": point("link_DFE", a), "E": self.end_effector()}

    def __repr__(self) -> str:
        return (f"Plant(physics_hz={self.rates.physics_hz}, substeps={self.substeps}, "
                f"payload_kg={self._payload_kg}, t={self.time_s:.4f} s)")
