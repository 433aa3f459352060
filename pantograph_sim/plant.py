"""The real plant: the full closed-chain pantograph simulated in PyBullet.

It plays the role of the paper's MSC-ADAMS model. Controllers see only what
:meth:`Plant.measure` returns (slider positions, optionally noisy, and slider
velocities); everything else here is for tests, studies and diagnostics.

Construction (see ``docs/real_plant.md`` for the reasons behind each item):

* the URDF is generated from the same sections (:func:`pantograph_sim.urdf.generate_urdf`)
  and loaded with ``URDF_USE_INERTIA_FROM_FILE`` (otherwise PyBullet recomputes
  the inertias from shapes) and a fixed base;
* the loops are closed with ``createConstraint``: point-to-point at C (bar
  A-C-D with bar B-C) and at F (bar D-F-E with bar B-F); three gear
  constraints stand for the orientation parallelograms (rocker at D against
  pitch at A, hinge at E against pitch at D, yaw at E against yaw at A);
  every constraint gets a high ``maxForce`` (the default 500 N saturates
  silently) and a high ERP;
* PyBullet's default velocity motors (which lock every joint, passive ones
  too) are switched off, link damping is zeroed (the default 0.04 bleeds
  energy), there are no collision shapes (no contacts), gravity is (0, -9.81, 0);
* the solver runs ``solver_iterations`` outer and ``inner_iterations``
  non-contact inner iterations down to ``solver_residual_threshold`` (PyBullet's
  1e-7 stops too early here) at the physics rate ``rates.physics_hz``, an
  integer multiple of the control rate; the slider force is re-applied at
  every physics step (PyBullet clears TORQUE_CONTROL forces after each step);
* ``staggered_correction`` makes the held force and the reported velocity
  second order in the physics step (PyBullet's integrator is a leapfrog whose
  kicks straddle the control instants), so that results do not depend on the
  physics rate (``docs/real_plant.md``, convergence study).

This module imports no rclpy and no messages.
"""

from __future__ import annotations

import functools
import math
import os
import tempfile
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
import pybullet

from pantograph_control.core.schema import ConfigError, mapping_to_dataclass, require_positive
from pantograph_control.core.settings import GRAVITY_M_S2, Geometry, Rates, require_payload_kg
from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.mechanism import MechanismSettings, PlantSettings, body_inertias
from pantograph_sim.urdf import JOINTS, SLIDER_JOINTS, generate_urdf

__all__ = ["PlantSettings", "Plant", "PlantDivergedError", "joint_positions", "flush_tiny", "GRAVITY_M_S2"]

#: Reported values smaller than this in magnitude are reported as exactly 0.0.
FLUSH_BELOW = 1e-300

#: The loop closure is measured every this many control periods (and at the first one after a reset) [-].
#: Non-finite states and the workspace are checked every period; an opened closure (the solver's
#: failure mode, which leaves the state finite and in the workspace for a while) is therefore
#: reported at most ``CLOSURE_CHECK_PERIODS - 1`` periods late (9 ms at 1 kHz). Measuring the gap
#: costs about two nominal inverse-dynamics calls, a tenth of that per period here.
CLOSURE_CHECK_PERIODS = 10


class PlantDivergedError(ValueError):
    """The simulation left its valid range (NaN, loop closure opened, or outside the workspace).

    The message says which, at what time and with which values; the plant must
    be :meth:`Plant.reset` before it is stepped again.
    """


class _Client:
    """One PyBullet physics server: ``client.f(...)`` calls ``pybullet.f(..., physicsClientId=id)``.

    (pybullet_utils.bullet_client does the same but prints ``argv[0]=`` on connect.)
    """

    def __init__(self, mode: int):
        self.id = pybullet.connect(mode)
        if self.id < 0:
            raise RuntimeError("could not start a PyBullet physics server")

    def __getattr__(self, name: str):
        attribute = getattr(pybullet, name)
        if callable(attribute):
            attribute = functools.partial(attribute, physicsClientId=self.id)
            setattr(self, name, attribute)  # cache: __getattr__ runs once per name
        return attribute


def flush_tiny(values) -> np.ndarray:
    """A float copy of ``values`` with every entry below :data:`FLUSH_BELOW` in magnitude set to 0.0.

    At rest the z slider and its force sit at ~1e-311 (subnormal numbers): far below
    any measurement, slow to compute with and confusing to read in a bag.
    """
    return np.array(_flushed(values))


def _flushed(values) -> list[float]:
    """:func:`flush_tiny` as a list of floats (plain Python: numpy is slow at size 3); NaN stays NaN."""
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


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def joint_positions(kinematics: PantographKinematics, q) -> dict[str, float]:
    """Every tree joint's position [m or rad] at slider configuration ``q`` [m].

    Derived from :meth:`PantographKinematics.points` and ``angles`` (the chosen
    assembly mode), with the URDF's frame conventions (see
    :mod:`pantograph_sim.urdf`): yaws are ``phi`` (minus ``phi`` at E, which
    keeps the platform's yaw at zero); bar pitches are the in-plane directions
    of A->D, B->C, B->F and D->E; the rocker at D and the hinge at E undo the
    pitch of the bar they ride on, so their world pitch is zero.
    """
    points = kinematics.points(q)
    theta1, _theta2, phi = kinematics.angles(q)
    h = np.array([math.cos(phi), 0.0, -math.sin(phi)])

    def pitch(vector):
        return math.atan2(float(vector[1]), float(np.dot(vector, h)))

    pitch_de = pitch(points.E - points.D)
    return {
        "slider_x": float(q[0]),
        "yaw_B": phi,
        "pitch_BC": pitch(points.C - points.B),
        "pitch_BF": pitch(points.F - points.B),
        "slider_y": float(q[1]),
        "slider_z": float(q[2]),
        "yaw_A": phi,
        "pitch_A": theta1,
        "rocker_D": -theta1,
        "pitch_D": pitch_de,
        "pitch_E": -pitch_de,
        "yaw_E": -phi,
    }


def _rotate(quaternion, vector) -> tuple[float, float, float]:
    """Rotate ``vector`` by the unit quaternion (x, y, z, w) (plain floats: numpy is slow at size 3)."""
    x, y, z, w = quaternion
    vx, vy, vz = vector
    # t = 2 u x v; v' = v + w t + u x t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


class Plant:
    """The closed-chain pantograph in its own PyBullet physics client.

    Parameters
    ----------
    settings : pantograph_control.core.settings.Settings, optional
        The project settings; its ``geometry``, ``mechanism``, ``plant``,
        ``rates`` and ``payload_kg`` are used unless given explicitly below.
    geometry, mechanism, plant, rates : optional
        Explicit sections (override ``settings``; defaults when both are absent).
    payload_kg : float, optional
        Initial payload at E [kg], 0 to 4.
    gui : bool
        Open a PyBullet GUI instead of DIRECT (for looking at it; y axis up).

    Notes
    -----
    Several plants may coexist (each has its own client). Use :meth:`close`
    or a ``with`` block to free the client.
    """

    def __init__(
        self,
        settings=None,
        *,
        geometry: Geometry | None = None,
        mechanism: MechanismSettings | None = None,
        plant: PlantSettings | None = None,
        rates: Rates | None = None,
        payload_kg: float | None = None,
        gui: bool = False,
    ):
        def pick(explicit, name, default):
            if explicit is not None:
                return explicit
            value = getattr(settings, name, None) if settings is not None else None
            return value if value is not None else default()

        self.geometry: Geometry = pick(geometry, "geometry", Geometry)
        self.mechanism: MechanismSettings = pick(mechanism, "mechanism", MechanismSettings)
        self.settings: PlantSettings = pick(plant, "plant", PlantSettings)
        self.rates: Rates = pick(rates, "rates", Rates)
        if payload_kg is None:
            payload_kg = getattr(settings, "payload_kg", 0.0) if settings is not None else 0.0
        self.kinematics = PantographKinematics(self.geometry)
        self.substeps = self.rates.physics_substeps
        self.physics_dt_s = 1.0 / self.rates.physics_hz
        self.control_period_s = self.rates.control_period_s

        self._client = _Client(pybullet.GUI if gui else pybullet.DIRECT)
        self._p = self._client
        self._closed = False
        try:
            self._build(gui)
        except Exception:
            self.close()
            raise
        self._rng = np.random.default_rng(self.settings.noise_seed)
        self._noise_std_m = math.sqrt(self.settings.noise_variance_m2)
        self.time_s = 0.0
        self._force = [0.0, 0.0, 0.0]  # force held over the last period [N]
        self._brake_limit_N: float | None = None  # holding brake: None = released
        self.brake_force_applied_N = np.zeros(3)
        self._payload_kg = 0.0
        self.set_payload(payload_kg)
        self.reset(self._home())

    # ------------------------------------------------------------------ build
    def _build(self, gui: bool) -> None:
        p = self._p
        if gui:
            p.configureDebugVisualizer(pybullet.COV_ENABLE_Y_AXIS_UP, 1)
        p.setGravity(0.0, -GRAVITY_M_S2, 0.0)
        s = self.settings
        p.setPhysicsEngineParameter(
            fixedTimeStep=self.physics_dt_s,
            numSubSteps=0,
            numSolverIterations=s.solver_iterations,
            numNonContactInnerIterations=s.inner_iterations,
            solverResidualThreshold=s.solver_residual_threshold,
            erp=s.erp,
            deterministicOverlappingPairs=1,
        )
        text = generate_urdf(self.geometry, self.mechanism)
        # loadURDF needs a file; write the generated text next to nothing else and remove it.
        handle, path = tempfile.mkstemp(suffix=".urdf", prefix="pantograph_")
        try:
            with os.fdopen(handle, "w", encoding="utf-8") as stream:
                stream.write(text)
            self.body = p.loadURDF(
                path,
                useFixedBase=True,
                flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
            )
        finally:
            os.unlink(path)

        n = p.getNumJoints(self.body)
        self.joint_index = {p.getJointInfo(self.body, j)[1].decode(): j for j in range(n)}
        # A link's index is its inbound joint's index; links are named after their child.
        self.link_index = {p.getJointInfo(self.body, j)[12].decode(): j for j in range(n)}
        missing = set(JOINTS) - set(self.joint_index)
        if missing:
            raise RuntimeError(f"generated URDF lacks joints {sorted(missing)}")
        self._all_joints = [self.joint_index[name] for name in JOINTS]
        self._sliders = [self.joint_index[name] for name in SLIDER_JOINTS]

        # Default velocity motors lock every joint (passive ones too): switch them off.
        p.setJointMotorControlArray(
            self.body, self._all_joints, pybullet.VELOCITY_CONTROL, forces=[0.0] * len(self._all_joints)
        )
        # Default damping 0.04 bleeds energy; zero it everywhere (base included).
        for link in [-1, *self._all_joints]:
            p.changeDynamics(self.body, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0)

        inertia = body_inertias(self.mechanism, self.geometry)
        a, b = self.geometry.a_m, self.geometry.b_m

        def com_frame(link_name, point_in_link):
            # createConstraint pivots are in the link's centre-of-mass frame.
            return tuple(np.subtract(point_in_link, inertia[link_name].com_m))

        # (parent link, point on parent, child link, point on child), points in URDF link frames [m].
        self._closures = (
            ("C", "link_ACD", (a, 0.0, 0.0), "link_BC", (a, 0.0, 0.0)),
            ("F", "link_DFE", (a, 0.0, 0.0), "link_BF", (b, 0.0, 0.0)),
        )
        self.constraints = {}
        for label, parent, at_parent, child, at_child in self._closures:
            cid = p.createConstraint(
                self.body,
                self.link_index[parent],
                self.body,
                self.link_index[child],
                pybullet.JOINT_POINT2POINT,
                [0.0, 0.0, 0.0],
                com_frame(parent, at_parent),
                com_frame(child, at_child),
            )
            p.changeConstraint(cid, maxForce=s.constraint_max_force_N, erp=s.erp)
            self.constraints[label] = cid
        # Orientation parallelograms as 1:1 transmissions: q_a + q_b = 0 for each pair.
        self._gears = (
            ("rocker_D", "rocker_D", "link_ACD"),  # in-plane parallelogram A -> D
            ("hinge_E", "hinge_E", "link_DFE"),  # in-plane parallelogram D -> E
            ("yaw_E", "platform_E", "yoke_A"),  # vertical-axis parallelograms A -> E
        )
        for label, link_a, link_b in self._gears:
            cid = p.createConstraint(
                self.body,
                self.link_index[link_a],
                self.body,
                self.link_index[link_b],
                pybullet.JOINT_GEAR,
                [0.0, 0.0, 1.0],
                [0.0, 0.0, 0.0],
                [0.0, 0.0, 0.0],
            )
            p.changeConstraint(cid, gearRatio=1.0, maxForce=s.constraint_max_force_N, erp=s.erp)
            self.constraints[label] = cid
        self._closure_links = [self.link_index[name] for name in ("link_ACD", "link_BC", "link_DFE", "link_BF")]
        self._platform = self.link_index["platform_E"]

    def _home(self) -> np.ndarray:
        # The trajectories' home (Table 2 start) if this geometry allows it, otherwise a pose
        # half-way between the plane-angle margin and the reach limit.
        home = np.array([0.1487, 0.0031, 0.0])
        if self.kinematics.in_workspace(home):
            return home
        g = self.geometry
        return np.array([0.5 * (g.min_plane_radius_m + 2.0 * g.max_reach_ratio * g.a_m), 0.0, 0.0])

    # --------------------------------------------------------------- lifetime
    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        if not self._closed:
            self._closed = True
            try:
                self._client.disconnect()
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

    # ---------------------------------------------------------------- payload
    @property
    def payload_kg(self) -> float:
        """Payload carried by the platform at E [kg]."""
        return self._payload_kg

    @payload_kg.setter
    def payload_kg(self, value: float) -> None:
        self.set_payload(value)

    def set_payload(self, kg: float) -> None:
        """Set the payload at E [kg], 0 to 4; takes effect at the next step.

        The payload is a point mass at the platform's centre of mass (E), so
        only the platform's mass changes, not its inertia.
        """
        kg = require_payload_kg(kg)
        self._p.changeDynamics(self.body, self._platform, mass=self.mechanism.platform_E_kg + kg)
        self._payload_kg = kg

    # ------------------------------------------------------------------ brake
    @property
    def braked(self) -> bool:
        """True while the holding brake is engaged (:meth:`engage_brake`)."""
        return self._brake_limit_N is not None

    def engage_brake(self, max_force_N: float | None = None) -> None:
        """Engage the holding brake: the drives are off and every slider is braked to rest.

        Each slider gets a PyBullet velocity motor with target velocity 0 and at most
        ``max_force_N`` [N] (default ``plant.brake_force_N``): a moving slider is
        decelerated by a bounded force (it stops over a distance, like a real brake,
        not instantly), a slider at rest is held against gravity (the y axis would
        otherwise fall). Unlike :meth:`reset`, time keeps running and nothing is
        re-placed: :meth:`step` advances as usual, with no drive force. Engaging an
        engaged brake only changes its force limit.
        """
        limit = self.settings.brake_force_N if max_force_N is None else require_positive(
            "brake max_force_N", max_force_N)
        self._p.setJointMotorControlArray(self.body, self._sliders, pybullet.VELOCITY_CONTROL,
                                          targetVelocities=[0.0] * 3, forces=[limit] * 3)
        self._brake_limit_N = float(limit)

    def release_brake(self) -> None:
        """Release the holding brake (idempotent): the next :meth:`step` drives with its force again.

        The first physics step after a release takes the new force whole (the brake,
        not the drive, held the sliders over the last period).
        """
        if self._brake_limit_N is None:
            return
        self._p.setJointMotorControlArray(self.body, self._sliders, pybullet.VELOCITY_CONTROL,
                                          forces=[0.0] * 3)
        self._brake_limit_N = None
        self._previous_force = None
        self.brake_force_applied_N = np.zeros(3)

    # ------------------------------------------------------------------ state
    def reset(self, q, qd=None) -> None:
        """Put the mechanism at slider positions ``q`` [m] and velocities ``qd`` [m/s].

        Every tree joint is set consistently (:func:`joint_positions`; passive
        joint rates by central differences along ``qd``), so the loops start
        closed. Time restarts at 0 and the noise generator is re-seeded. The holding
        brake keeps its state (engaged or released).

        Raises
        ------
        pantograph_control.core.kinematics.WorkspaceError
            If ``q`` is outside the workspace.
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
            rates = {k: _wrap(plus[k] - minus[k]) / (2.0 * eps) for k in positions}
        for name, index in self.joint_index.items():
            self._p.resetJointState(self.body, index, positions[name], rates[name])
        self.time_s = 0.0
        self._force = [0.0, 0.0, 0.0]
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
        """Advance one control period holding the slider forces ``force`` [N] (x, y, z).

        While the holding brake is engaged the drives are off: ``force`` must be None or
        zero (``last_force_N`` is then zero; the brake's force is in
        ``brake_force_applied_N``). ``force=None`` means zero.

        Raises
        ------
        PlantDivergedError
            If the state becomes non-finite, the loop closure opens beyond
            ``plant.max_closure_error_m`` or the sliders leave the workspace.
            The plant then refuses to step until :meth:`reset`.
        ValueError
            If ``force`` is not 3 finite numbers, or is not zero while the brake is engaged.
        """
        if self._diverged is not None:
            raise PlantDivergedError(f"plant diverged earlier ({self._diverged}); call reset() first")
        held = _force_list(force)  # plain floats from here on: numpy is slow at size 3
        if self._brake_limit_N is not None:
            if held != [0.0, 0.0, 0.0]:
                raise ValueError(f"the holding brake is engaged: no drive force, got {held} N "
                                 "(release_brake() first)")
            self._step_braked()
            return
        first = held
        previous = self._previous_force
        if self.settings.staggered_correction and previous is not None:
            # PyBullet integrates semi-implicitly (kick v with the force at x_k, then drift x):
            # a leapfrog whose kick at a control instant covers half a physics step on each
            # side of it. Giving that kick the mean of the old and new force puts the force
            # change exactly at the control instant (second order in the physics step).
            first = [0.5 * (previous[i] + held[i]) for i in range(3)]
        self._advance_one_period(first, held)
        self._previous_force = held
        self._force = _flushed(held)
        self._check()

    def _step_braked(self) -> None:
        """One control period with the drives off and the brake's velocity motors on."""
        states = self._advance_one_period(None, None)
        self._previous_force = None
        self._force = [0.0, 0.0, 0.0]
        self.brake_force_applied_N = np.array([st[3] for st in states])
        self._check()

    def _advance_one_period(self, first, held):
        """Run the physics substeps of one control period; returns the sliders' joint states.

        The slider forces are ``first`` [N] over the first substep and ``held`` over the others
        (None: no drive force). Updates the slider state at the control instant (the reported
        velocity with the half-step correction) and the plant's time.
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
            # The leapfrog velocity belongs to half a physics step before now: extrapolate it
            # to the control instant with the last physics step's acceleration.
            self._velocity = [raw[i] + 0.5 * (raw[i] - v_before[i]) for i in range(3)]
        else:
            self._velocity = raw
        self._end_effector = None
        self.time_s += self.control_period_s
        return states

    def _check(self) -> None:
        """Raise :class:`PlantDivergedError` if the state just reached is not valid.

        Finiteness and the workspace every period; the loop closure every
        :data:`CLOSURE_CHECK_PERIODS` periods (and at the first after a reset).
        """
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
                reason = (
                    f"loop-closure error {error:.3e} m exceeds plant.max_closure_error_m "
                    f"{self.settings.max_closure_error_m:.3e} m"
                )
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
        """Noise-free slider positions [m] and velocities [m/s] at the current control instant.

        With ``plant.staggered_correction`` the velocity is PyBullet's extrapolated by half a
        physics step (see :meth:`step`); :meth:`joint_state` gives PyBullet's raw values.
        """
        return np.array(_flushed(self._q)), np.array(_flushed(self._velocity))

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """What the controller sees: slider positions [m] (+ Gaussian noise if enabled) and velocities [m/s].

        The noise (variance ``plant.noise_variance_m2``, independent per axis
        and per call) is on positions only, as in the paper; velocities are
        the true ones (a velocity estimator working from positions is the
        controller side's business).
        """
        q, qd = self.true_state()
        if self._noise_std_m > 0.0:
            q = q + self._rng.normal(0.0, self._noise_std_m, 3)
        return q, qd

    def joint_state(self) -> dict[str, tuple[float, float]]:
        """Position and velocity of every tree joint, by name [m or rad, m/s or rad/s]."""
        states = self._p.getJointStates(self.body, self._all_joints)
        return {name: (s[0], s[1]) for name, s in zip(JOINTS, states)}

    def _link_frame(self, link: int) -> tuple[np.ndarray, tuple]:
        state = self._p.getLinkState(self.body, link, computeForwardKinematics=True)
        return np.array(state[4]), state[5]

    def point_of(self, link_name: str, point_in_link) -> np.ndarray:
        """World position [m] of a point given in a link's URDF frame [m]."""
        origin, orientation = self._link_frame(self.link_index[link_name])
        return origin + np.array(_rotate(orientation, point_in_link))

    def closure_errors_m(self) -> dict[str, float]:
        """Gap [m] between the two bodies at each point-to-point closure (C, F)."""
        # One call for the four links (forward kinematics included: valid right after reset too).
        states = self._p.getLinkStates(self.body, self._closure_links, computeForwardKinematics=1)
        frames = dict(zip(("link_ACD", "link_BC", "link_DFE", "link_BF"), states))
        gaps = {}
        for label, parent, at_parent, child, at_child in self._closures:
            sp, sc = frames[parent], frames[child]
            wp = _rotate(sp[5], at_parent)
            wc = _rotate(sc[5], at_child)
            gaps[label] = math.sqrt(sum((sp[4][i] + wp[i] - sc[4][i] - wc[i]) ** 2 for i in range(3)))
        return gaps

    def closure_error_m(self) -> float:
        """Largest loop-closure gap [m] (at C or F)."""
        return max(self.closure_errors_m().values())

    def end_effector(self) -> np.ndarray:
        """World position of E [m] (the platform's frame origin)."""
        if self._end_effector is None:  # read once per control period at most
            state = self._p.getLinkState(self.body, self._platform, computeForwardKinematics=True)
            self._end_effector = _flushed(state[4])
        return np.array(self._end_effector)

    def end_effector_orientation(self) -> np.ndarray:
        """Orientation quaternion (x, y, z, w) of the platform; identity when the mechanism holds it."""
        return np.array(self._link_frame(self._platform)[1])

    def end_effector_tilt_rad(self) -> float:
        """Rotation angle [rad] of the platform away from its fixed (identity) orientation."""
        x, y, z, w = (float(v) for v in self.end_effector_orientation())
        # atan2 of the vector part: accurate for tiny angles, where acos(w) rounds to 0.
        return 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), abs(w))

    def mechanism_points(self) -> dict[str, np.ndarray]:
        """Simulated world positions [m] of A, B, C, D, E, F (from the tree's links)."""
        a, b = self.geometry.a_m, self.geometry.b_m
        return {
            "A": self.point_of("link_ACD", (0.0, 0.0, 0.0)),
            "B": self.point_of("link_BC", (0.0, 0.0, 0.0)),
            "C": self.point_of("link_ACD", (a, 0.0, 0.0)),
            "D": self.point_of("link_ACD", (a + b, 0.0, 0.0)),
            "F": self.point_of("link_DFE", (a, 0.0, 0.0)),
            "E": self.end_effector(),
        }

    def __repr__(self) -> str:
        return (
            f"Plant(physics_hz={self.rates.physics_hz}, substeps={self.substeps}, "
            f"payload_kg={self._payload_kg}, t={self.time_s:.4f} s)"
        )
