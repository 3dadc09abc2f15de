"""Forward and inverse kinematics of a UR arm (Pinocchio for FK and Jacobians, closed-form IK).

All poses are (4, 4) transforms in the controller's ``base`` frame, metres; joints are (6,) radians.

- ``fk(q) -> T_base_flange``, ``fk_tcp(q) -> T_base_tcp = T_base_flange @ T_flange_tcp``.
- ``ik_all(T_base_tcp)`` gives up to 8 closed-form solutions (angles in (-pi, pi]), each checked by FK
  and polished by damped least squares on Pinocchio's Jacobian.
- ``ik(T_base_tcp, q_seed)`` picks the solution closest to the seed, with every joint shifted by a
  multiple of 2 pi to lie nearest the seed inside the joint limits.
- ``signature(q)`` is the arm configuration (shoulder, elbow, wrist), each +1 or -1; it changes only by
  passing through a singularity, so a change between neighbouring path samples is a configuration flip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from deftrack.core.transforms import check_transform, invert
from robot import ik_kernels
from robot.models import URModel, build_pinocchio_model, get_model

#: A closed-form solution is kept when its FK matches the target this well (m, rad).
_IK_ACCEPT_POS_M = 1e-6
_IK_ACCEPT_ROT_RAD = 1e-6
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class ConfigSignature:
    """Arm configuration, each +1 or -1.

    shoulder: which of the two base angles reaches the wrist (+1 "right", -1 "left" of the shoulder axis).
    elbow   : sign of sin(q3) (+1 / -1 are the two elbow postures; which is "up" depends on the shoulder).
    wrist   : sign of sin(q5) (a change is a wrist flip).
    """

    shoulder: int
    elbow: int
    wrist: int

    def __str__(self) -> str:
        return (f"shoulder {'right' if self.shoulder > 0 else 'left'}, "
                f"elbow {'+' if self.elbow > 0 else '-'}, wrist {'+' if self.wrist > 0 else '-'}")


def _wrap_pi(a: float) -> float:
    """Angle in (-pi, pi]."""
    w = math.remainder(a, _TWO_PI)
    return math.pi if w == -math.pi else w


class URKinematics:
    """Kinematics of one UR model with a fixed TCP.

    model         : ``ur3e``, ``ur5e``, ``ur10e`` or ``ur16e``.
    T_flange_tcp  : (4, 4) the tool tip in the flange frame (identity: TCP = flange).
    """

    def __init__(self, model: str = "ur5e", T_flange_tcp: np.ndarray | None = None) -> None:
        self._pin = pin
        self.ur: URModel = get_model(model)
        self.model_name = model
        self.set_tcp(np.eye(4) if T_flange_tcp is None else T_flange_tcp)
        self.pin_model = build_pinocchio_model(self.ur)
        self.pin_data = self.pin_model.createData()
        self.flange_frame_id = self.pin_model.getFrameId("flange")
        self.q_min = np.array(self.ur.q_min_rad, dtype=float)
        self.q_max = np.array(self.ur.q_max_rad, dtype=float)
        self.qd_max = np.array(self.ur.qd_max_radps)
        self._d = np.array(self.ur.d_m, dtype=float)
        self._a = np.array(self.ur.a_m, dtype=float)
        self._alpha = np.array(self.ur.alpha_rad, dtype=float)
        # The compiled kernels loaded with the first kinematics of a process (a second or so), not in the
        # middle of its first motion or check.
        ik_kernels.warm_up()

    def set_tcp(self, T_flange_tcp: np.ndarray) -> None:
        """Replace the TCP offset (4, 4)."""
        # Contiguous float64: the compiled kernels take them as they are.
        self.T_flange_tcp = np.ascontiguousarray(check_transform(T_flange_tcp, "T_flange_tcp"), dtype=float)
        self.T_tcp_flange = np.ascontiguousarray(invert(self.T_flange_tcp), dtype=float)

    # ----------------------------------------------------------------------------------- forward
    def fk(self, q: np.ndarray) -> np.ndarray:
        """(4, 4) ``T_base_flange`` at joints ``q`` (6,) rad."""
        pin = self._pin
        q = np.asarray(q, dtype=float).reshape(6)
        pin.forwardKinematics(self.pin_model, self.pin_data, q)
        pin.updateFramePlacement(self.pin_model, self.pin_data, self.flange_frame_id)
        return np.array(self.pin_data.oMf[self.flange_frame_id].homogeneous)

    def fk_tcp(self, q: np.ndarray) -> np.ndarray:
        """(4, 4) ``T_base_tcp`` at joints ``q`` (6,) rad."""
        return self.fk(q) @ self.T_flange_tcp

    def jacobian(self, q: np.ndarray, tcp: bool = True) -> np.ndarray:
        """(6, 6) geometric Jacobian of the TCP (or flange) at ``q``: rows [v (m/s); w (rad/s)] in base
        axes, columns per joint rad/s."""
        pin = self._pin
        q = np.asarray(q, dtype=float).reshape(6)
        J = np.array(pin.computeFrameJacobian(self.pin_model, self.pin_data, q, self.flange_frame_id,
                                              pin.ReferenceFrame.LOCAL_WORLD_ALIGNED))
        if tcp:
            # computeFrameJacobian leaves the flange placement in pin_data; shift the reference point
            # from the flange to the TCP: v_tcp = v_flange + w x r = v_flange - [r]x w.
            R = self.pin_data.oMf[self.flange_frame_id].rotation
            r = R @ self.T_flange_tcp[:3, 3]
            rx = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
            J[:3] -= rx @ J[3:]
        return J

    # ----------------------------------------------------------------------------------- limits
    def within_limits(self, q: np.ndarray, margin_rad: float = 0.0) -> bool:
        """True when every joint of ``q`` (6,) is inside the position limits (shrunk by ``margin_rad``)."""
        q = np.asarray(q, dtype=float).reshape(6)
        return bool(np.all(q >= self.q_min + margin_rad) and np.all(q <= self.q_max - margin_rad))

    def signature(self, q: np.ndarray) -> ConfigSignature:
        """Configuration of ``q`` (6,) rad: shoulder branch, elbow and wrist signs."""
        return ConfigSignature(*self.signature_codes(q).tolist()[0])

    def signatures(self, Q: np.ndarray) -> list[ConfigSignature]:
        """:meth:`signature` of every row of ``Q`` (M, 6) rad at once."""
        return [ConfigSignature(a, b, c) for a, b, c in self.signature_codes(Q).tolist()]

    def signature_codes(self, Q: np.ndarray) -> np.ndarray:
        """(M, 3) int: the shoulder, elbow and wrist signs (+-1) of :meth:`signatures` for ``Q`` (M, 6) rad
        (:func:`robot.ik_kernels.signature_codes`)."""
        Q = np.ascontiguousarray(np.asarray(Q, dtype=float).reshape(-1, 6))
        out = np.empty((len(Q), 3), dtype=np.int64)
        ik_kernels.signature_codes(Q, self._d, self._a, self._alpha, out)
        return out

    def path_changes(self, Q: np.ndarray, solved: np.ndarray, line: np.ndarray, step_rad: np.ndarray,
                     q_current: np.ndarray, step_limit_rad: float
                     ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The configuration along a path's samples ``Q`` (N, 6) rad from ``q_current`` (6,)
        (:func:`robot.ik_kernels.path_changes`): (the largest step (rad) of the solved samples on a line,
        (N, 3) the configuration before each solved sample and (N, 3) its own (0 elsewhere), (N,) the samples
        to report (not solved, or on a line with a configuration change or a step above
        ``step_limit_rad``), (3,) the last solved sample's configuration)."""
        n = len(Q)
        before, after = np.empty((n, 3), dtype=np.int64), np.empty((n, 3), dtype=np.int64)
        flagged, sig_last = np.empty(n, dtype=bool), np.empty(3, dtype=np.int64)
        largest = ik_kernels.path_changes(Q, solved, line, step_rad, q_current, self._d, self._a, self._alpha,
                                          float(step_limit_rad), before, after, flagged, sig_last)
        return float(largest), before, after, flagged, sig_last

    # ----------------------------------------------------------------------------------- inverse
    def refine(self, T_base_tcp: np.ndarray, q: np.ndarray, iterations: int = 10,
               damping: float = 1e-6) -> np.ndarray:
        """Polish ``q`` towards ``T_base_tcp`` by damped least squares on Pinocchio's Jacobian."""
        log3 = self._pin.log3
        p_target, R_target = T_base_tcp[:3, 3], T_base_tcp[:3, :3]
        q = np.asarray(q, dtype=float).copy()
        for _ in range(iterations):
            T = self.fk_tcp(q)
            # Error in base axes at the TCP: translation difference and rotation log.
            err = np.concatenate([p_target - T[:3, 3], log3(R_target @ T[:3, :3].T)])
            if float(err @ err) < 1e-26:
                break
            J = self.jacobian(q)
            q = q + J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), err)
        return q

    def pose_error(self, q: np.ndarray, T_base_tcp: np.ndarray) -> tuple[float, float]:
        """(position error m, rotation error rad) of FK(q) against the target."""
        T = self.fk_tcp(q)
        dp = float(np.linalg.norm(T[:3, 3] - T_base_tcp[:3, 3]))
        # log3 rather than acos of the trace: acos loses half the digits near zero.
        dr = float(np.linalg.norm(self._pin.log3(T[:3, :3].T @ T_base_tcp[:3, :3])))
        return dp, dr

    def ik_all(self, T_base_tcp: np.ndarray, q6_default: float = 0.0) -> list[np.ndarray]:
        """Every IK solution (up to 8) for the TCP pose ``T_base_tcp`` (4, 4), angles in (-pi, pi]: the
        closed form (wrist centre -> q1, q5, q6, then the planar shoulder/elbow -> q2, q3, q4;
        :func:`robot.ik_kernels.closed_form`), each verified by FK; at a wrist singularity (sin q5 = 0) q6
        is not determined and ``q6_default`` is used. A candidate that rounding (acos/asin near +-1) left
        further than 1e-10 from the pose is polished on the Jacobian and kept when within 1 micrometre /
        1 microradian."""
        T_base_tcp = np.ascontiguousarray(check_transform(T_base_tcp, "T_base_tcp"), dtype=float)
        Q, valid, exact = np.zeros((8, 6)), np.zeros(8, dtype=bool), np.zeros(8, dtype=bool)
        ik_kernels.solutions(T_base_tcp, float(q6_default), self._d, self._a, self._alpha, self.T_flange_tcp,
                             self.T_tcp_flange, Q, valid, exact, np.zeros((10, 4, 4)), np.zeros((8, 4, 4)))
        sols = []
        for c in np.flatnonzero(valid).tolist():
            q = Q[c]
            if not exact[c]:
                q = np.array([_wrap_pi(v) for v in self.refine(T_base_tcp, q, iterations=3)])
                dp, dr = self.pose_error(q, T_base_tcp)
                if not (dp < _IK_ACCEPT_POS_M and dr < _IK_ACCEPT_ROT_RAD):
                    continue
            sols.append(q)
        return sols

    def nearest_turns(self, Q: np.ndarray, q_seed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each row of ``Q`` (M, 6) rad with every joint shifted by whole turns to lie nearest ``q_seed`` (6,)
        inside the limits (:func:`robot.ik_kernels.nearest_turns`): (M, 6) rad and (M,) whether the row has
        such a turn for every joint."""
        Q = np.ascontiguousarray(np.asarray(Q, dtype=float).reshape(-1, 6))
        out, ok = np.empty_like(Q), np.empty(len(Q), dtype=bool)
        ik_kernels.nearest_turns(Q, np.ascontiguousarray(q_seed, dtype=float).reshape(6), self.q_min, self.q_max,
                                 out, ok)
        return out, ok

    def ik(self, T_base_tcp: np.ndarray, q_seed: np.ndarray) -> np.ndarray | None:
        """The IK solution for ``T_base_tcp`` (4, 4) closest (max joint difference, rad) to ``q_seed``
        (6,) inside the joint limits, or None when the pose is out of reach."""
        q_seed = np.asarray(q_seed, dtype=float).reshape(6)
        sols = self.ik_all(T_base_tcp, q6_default=q_seed[5])
        if not sols:
            return None
        turned, ok = self.nearest_turns(np.array(sols), q_seed)
        best, best_cost = None, math.inf
        for qs, cost in zip(turned[ok], np.abs(turned[ok] - q_seed).max(axis=1).tolist(), strict=True):
            if cost < best_cost:
                best, best_cost = qs, cost
        return best

    def ik_near(self, T_base_tcp: np.ndarray, q_seed: np.ndarray, max_step_rad: float = 0.5) -> np.ndarray | None:
        """Fast IK for small moves: damped least squares from the seed (no branch search). Returns None
        when it does not converge to 1 micrometre or the solution is more than ``max_step_rad`` away
        or outside the joint limits; callers then fall back to :meth:`ik`."""
        q = self.refine(T_base_tcp, np.asarray(q_seed, dtype=float).reshape(6), iterations=8)
        dp, dr = self.pose_error(q, T_base_tcp)
        if dp > _IK_ACCEPT_POS_M or dr > _IK_ACCEPT_ROT_RAD:
            return None
        if float(np.max(np.abs(q - q_seed))) > max_step_rad or not self.within_limits(q):
            return None
        return q

    # ----------------------------------------------------------------------------------- batched
    def fk_batch(self, Q: np.ndarray) -> np.ndarray:
        """(N, 4, 4) ``T_base_tcp`` at joints ``Q`` (N, 6) rad (the DH product, as :meth:`fk_tcp`)."""
        Q = np.ascontiguousarray(np.asarray(Q, dtype=float).reshape(-1, 6))
        return ik_kernels.fk_batch(Q, self._d, self._a, self._alpha, self.T_flange_tcp)

    def joint_line_tcp_step(self, q0: np.ndarray, dq: np.ndarray, u: np.ndarray) -> float:
        """The largest TCP distance (m) between consecutive samples ``q0 + u[i] dq`` ((6,) rad, ``u`` (n,),
        n >= 2) of a straight joint path (:func:`robot.ik_kernels.joint_line_tcp_step`)."""
        return float(ik_kernels.joint_line_tcp_step(np.ascontiguousarray(q0, dtype=float).reshape(6),
                                                    np.ascontiguousarray(dq, dtype=float).reshape(6),
                                                    np.ascontiguousarray(u, dtype=float), self._d, self._a,
                                                    self._alpha, self.T_flange_tcp))

    def ik_path(self, T_path: np.ndarray | list[np.ndarray], q_start: np.ndarray) -> list[np.ndarray | None]:
        """The joints along a path of TCP poses (N, 4, 4), each the solution nearest the previous one (the
        first nearest ``q_start`` (6,) rad): what calling :meth:`ik` sample by sample gives (see
        :meth:`ik_path_arrays`). A sample without a solution is None, and the next one is chosen nearest
        the last solved."""
        Q, solved = self.ik_path_arrays(T_path, q_start)
        return [Q[k] if ok else None for k, ok in enumerate(solved.tolist())]

    def ik_path_arrays(self, T_path: np.ndarray | list[np.ndarray], q_start: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`ik_path` as arrays: (N, 6) joints (rad; NaN where there is no solution) and (N,) whether
        each sample has one. The closed form, its FK check and the choice are compiled
        (:func:`robot.ik_kernels.ik_walk`); samples the kernel cannot settle alone (a wrist singularity, a
        candidate needing the Jacobian polish) go through :meth:`ik`."""
        Ts = np.ascontiguousarray(np.asarray(T_path, dtype=float).reshape(-1, 4, 4))
        n = len(Ts)
        q_prev = np.array(q_start, dtype=float).reshape(6)  # a copy: the walk moves it along
        out = np.full((n, 6), np.nan)
        status = np.full(n, ik_kernels.NOT_REACHED, dtype=np.int8)
        i = 0
        while i < n:
            i = ik_kernels.ik_walk(Ts, i, q_prev, self._d, self._a, self._alpha, self.T_flange_tcp,
                                   self.T_tcp_flange, self.q_min, self.q_max, out, status)
            if i < n:
                q = self.ik(Ts[i], q_prev)
                if q is None:
                    status[i] = ik_kernels.NO_SOLUTION
                else:
                    status[i] = ik_kernels.SOLVED
                    out[i] = q
                    q_prev[:] = q
                i += 1
        return out, status == ik_kernels.SOLVED
