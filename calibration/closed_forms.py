"""The pairwise hand-eye closed forms of OpenCV's ``calibrateHandEye`` (Park-Martin, Horaud-Dornaika,
Andreff, Daniilidis) and the robot-world ones of ``calibrateRobotWorldHandEye`` (Shah, Li) computed for many
subsets of the samples at once.

Each of them builds one equation per pair of samples (every pair i < j) and solves them by least squares;
OpenCV does that with a few dozen small matrix objects per pair, which made the leave-one-out folds (20
folds of 171 pairs each) the larger half of a solve's time. Here every pair's terms are computed once for
the whole set, and each subset (a fold leaves one sample out) gathers its pairs and solves in one batched
pass. The robot-world methods' equations are one block per sample (:class:`SampleTerms`), a subset's are
its samples' blocks. The equations are OpenCV's, and so are the results: ``tests/calibration/test_closed_forms.py``
checks that they equal ``calibrateHandEye``'s and ``calibrateRobotWorldHandEye``'s.

Notation as OpenCV's: ``Hg`` (n, 4, 4) gripper-to-base (inv(G) in both set-ups), ``Hc`` (n, 4, 4)
target-to-camera (T_camera_board); the result is camera-to-gripper, X of :mod:`calibration.model`.
"""

from __future__ import annotations

import numpy as np

from calibration.model import invert_many

#: The methods computed here. Tsai-Lenz stays OpenCV's: OpenCV's Tsai rotation is not the exact least-squares
#: solution of its equations (it sits about 1e-5 from it), so no reimplementation equals it.
PAIRWISE_METHODS = ("park", "horaud", "andreff", "daniilidis")


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    """(P, 4) unit quaternions (w, x, y, z) of rotations (P, 3, 3), w >= 0, by the branch on the trace and
    the largest diagonal term as OpenCV's (Horaud's and Daniilidis' equations pair two rotations'
    quaternions, so their signs must agree: with w >= 0 they do, and the results are OpenCV's also for
    rotations past 90 deg)."""
    m00, m01, m02 = R[:, 0, 0], R[:, 0, 1], R[:, 0, 2]
    m10, m11, m12 = R[:, 1, 0], R[:, 1, 1], R[:, 1, 2]
    m20, m21, m22 = R[:, 2, 0], R[:, 2, 1], R[:, 2, 2]
    trace = m00 + m11 + m22
    cases = [trace > 0, (m00 > m11) & (m00 > m22), m11 > m22]
    with np.errstate(invalid="ignore", divide="ignore"):
        s = [np.sqrt(trace + 1.0) * 2, np.sqrt(1.0 + m00 - m11 - m22) * 2, np.sqrt(1.0 + m11 - m00 - m22) * 2,
             np.sqrt(1.0 + m22 - m00 - m11) * 2]
        per_case = [
            (0.25 * s[0], (m21 - m12) / s[0], (m02 - m20) / s[0], (m10 - m01) / s[0]),
            ((m21 - m12) / s[1], 0.25 * s[1], (m01 + m10) / s[1], (m02 + m20) / s[1]),
            ((m02 - m20) / s[2], (m01 + m10) / s[2], 0.25 * s[2], (m12 + m21) / s[2]),
            ((m10 - m01) / s[3], (m02 + m20) / s[3], (m12 + m21) / s[3], 0.25 * s[3]),
        ]
    q = np.stack([np.select(cases, [c[k] for c in per_case[:3]], per_case[3][k]) for k in range(4)], axis=1)
    return q * np.where(q[:, :1] < 0, -1.0, 1.0)


def _rotvec(R: np.ndarray) -> np.ndarray:
    """(P, 3) rotation vectors of rotations (P, 3, 3), angle in [0, pi], by their quaternions (w >= 0):
    angle 2 atan2(|v|, w) along v, as ``cv2.Rodrigues`` gives them to rounding (computed here for every
    pair at once; scipy's ``Rotation`` would do the same, at half a second of import on the solve's path)."""
    q = _quat_wxyz(R)
    w, v = q[:, 0], q[:, 1:]
    n = np.sqrt(np.sum(v * v, axis=1))
    small = n < 1e-12
    # 2 atan2(n, w) / n tends to 2 / w as the angle goes to zero.
    scale = np.where(small, 2.0 / np.where(small, w, 1.0), 2.0 * np.arctan2(n, w) / np.where(small, 1.0, n))
    return v * scale[:, None]


def _quat_multiply(s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(m, 4) quaternion products s t of (m, 4) quaternions (w, x, y, z), each term as OpenCV's ``qmult``."""
    s0, s1, s2, s3 = s.T
    t0, t1, t2, t3 = t.T
    return np.stack([s0 * t0 - s1 * t1 - s2 * t2 - s3 * t3, s0 * t1 + s1 * t0 + s2 * t3 - s3 * t2,
                     s0 * t2 - s1 * t3 + s2 * t0 + s3 * t1, s0 * t3 + s1 * t2 - s2 * t1 + s3 * t0], axis=1)


def _skew(v: np.ndarray) -> np.ndarray:
    """(m, 3, 3) cross-product matrices of (m, 3) vectors."""
    S = np.zeros((len(v), 3, 3))
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return S


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(m, 3, 3) rotations of quaternions (m, 4) (w, x, y, z)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([
        np.stack([1 - 2 * y * y - 2 * z * z, 2 * x * y - 2 * z * w, 2 * x * z + 2 * y * w], axis=1),
        np.stack([2 * x * y + 2 * z * w, 1 - 2 * x * x - 2 * z * z, 2 * y * z - 2 * x * w], axis=1),
        np.stack([2 * x * z - 2 * y * w, 2 * y * z + 2 * x * w, 1 - 2 * x * x - 2 * y * y], axis=1),
    ], axis=1)


def _lstsq(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(m, k) least-squares solutions of (m, r, k) full-rank systems with right-hand sides (m, r).

    By the normal equations followed by one step of iterative refinement on the residual, which brings
    the solution to what an SVD gives (within 1e-14 on these systems) at a fraction of a batched SVD's cost."""
    At = np.swapaxes(A, 1, 2)
    N = At @ A
    x = np.linalg.solve(N, (At @ b[..., None]))[..., 0]
    r = b - (A @ x[..., None])[..., 0]
    return x + np.linalg.solve(N, (At @ r[..., None]))[..., 0]


def normalize_rotation(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((m, 3, 3) nearest rotations, (m,) bool ok) of (m, 3, 3) estimates: scaled to unit determinant,
    projected by SVD, a reflection turned into a rotation; ``ok`` is False where the determinant is
    (numerically) zero and no rotation can be read."""
    det = np.linalg.det(R)
    ok = np.abs(det) >= np.finfo(np.float32).eps
    safe = np.where(ok, det, 1.0)
    R = np.cbrt(np.sign(safe) / np.abs(safe))[:, None, None] * R
    U, _, Vt = np.linalg.svd(R)
    flip = np.where(np.linalg.det(U @ Vt) < 0, -1.0, 1.0)
    D = np.zeros((len(R), 3, 3))
    D[:, 0, 0] = D[:, 1, 1] = 1.0
    D[:, 2, 2] = flip
    return U @ D @ Vt, ok


class PairTerms:
    """Every pair's motions of one data set, computed once for any number of subsets.

    Hg, Hc : (n, 4, 4) as in the module notes. ``pair_index[i, j]`` (i < j) is the pair's row."""

    def __init__(self, Hg: np.ndarray, Hc: np.ndarray) -> None:
        n = len(Hg)
        self.n = n
        i, j = np.triu_indices(n, 1)
        self.pair_index = np.full((n, n), -1, dtype=int)
        self.pair_index[i, j] = np.arange(len(i))
        Hgij = invert_many(Hg[j]) @ Hg[i]
        Hcij = Hc[j] @ invert_many(Hc[i])
        self.Rg, self.tg = Hgij[:, :3, :3], Hgij[:, :3, 3]
        self.Rc, self.tc = Hcij[:, :3, :3], Hcij[:, :3, 3]
        self._cache: dict[str, np.ndarray] = {}

    def pairs(self, subsets: np.ndarray) -> np.ndarray:
        """(m, K) the pair rows of each subset ((m, s) sample indices, ascending), in OpenCV's order."""
        a, b = np.triu_indices(subsets.shape[1], 1)
        return self.pair_index[subsets[:, a], subsets[:, b]]

    def _translation(self, R: np.ndarray, pairs: np.ndarray) -> np.ndarray:
        """(m, 3) t of (I - Rg_ij) t = tg_ij - R tc_ij over each subset's pairs, for its rotation R (m, 3, 3)."""
        m, K = pairs.shape
        A = (np.eye(3) - self.Rg[pairs]).reshape(m, 3 * K, 3)
        b = (self.tg[pairs] - np.einsum("mij,mkj->mki", R, self.tc[pairs])).reshape(m, 3 * K)
        return _lstsq(A, b)

    def park(self, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if "park" not in self._cache:
            a, b = _rotvec(self.Rg), _rotvec(self.Rc)
            self._cache["park"] = b[:, :, None] * a[:, None, :]
        M = self._cache["park"][pairs].sum(axis=1)
        # R = (M^T M)^(-1/2) M^T; motion about one axis only leaves M^T M singular, and R NaN (as OpenCV's).
        lam, V = np.linalg.eigh(np.swapaxes(M, 1, 2) @ M)
        with np.errstate(invalid="ignore", divide="ignore"):
            R = (V / np.sqrt(lam)[:, None, :]) @ np.swapaxes(V, 1, 2) @ np.swapaxes(M, 1, 2)
        return R, self._translation(R, pairs)

    def horaud(self, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if "horaud" not in self._cache:
            g, c = _quat_wxyz(self.Rg), _quat_wxyz(self.Rc)
            r0, rx, ry, rz = g.T
            Q = np.stack([np.stack([r0, -rx, -ry, -rz], 1), np.stack([rx, r0, -rz, ry], 1),
                          np.stack([ry, rz, r0, -rx], 1), np.stack([rz, -ry, rx, r0], 1)], 1)
            r0, rx, ry, rz = c.T
            W = np.stack([np.stack([r0, -rx, -ry, -rz], 1), np.stack([rx, r0, rz, -ry], 1),
                          np.stack([ry, -rz, r0, rx], 1), np.stack([rz, ry, -rx, r0], 1)], 1)
            D = Q - W
            self._cache["horaud"] = np.swapaxes(D, 1, 2) @ D
        A = self._cache["horaud"][pairs].sum(axis=1)
        _, V = np.linalg.eigh(A)
        R = _quat_to_matrix(V[:, :, 0])  # the eigenvector of the smallest eigenvalue
        return R, self._translation(R, pairs)

    def andreff(self, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if "andreff" not in self._cache:
            P = len(self.Rg)
            A = np.zeros((P, 12, 13))
            A[:, :9, :9] = np.eye(9) - np.einsum("pab,pcd->pacbd", self.Rg, self.Rc).reshape(P, 9, 9)
            A[:, 9:, :9] = np.einsum("ab,pc->pabc", np.eye(3), self.tc).reshape(P, 3, 9)
            A[:, 9:, 9:12] = np.eye(3) - self.Rg
            A[:, 9:, 12] = self.tg
            self._cache["andreff"] = A
        m, K = pairs.shape
        rows = self._cache["andreff"][pairs]
        x = _lstsq(rows[..., :12].reshape(m, 12 * K, 12), rows[..., 12].reshape(m, 12 * K))
        R, ok = normalize_rotation(x[:, :9].reshape(m, 3, 3))
        return R, x[:, 9:], ok

    def daniilidis(self, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Daniilidis' dual quaternions: each pair's 6 x 8 equations T (eq. 31), the solution in the span of
        T's two right singular vectors of the smallest singular values (eqs. 34, 35). Those are the
        eigenvectors of the two smallest eigenvalues of T^T T, which sums over the pairs, so a subset's is a
        sum of 8 x 8 blocks computed once; the solution depends neither on the basis chosen in that span nor
        on the vectors' signs."""
        if "daniilidis" not in self._cache:
            blocks = []
            for R, t in ((self.Rg, self.tg), (self.Rc, self.tc)):
                q = _quat_wxyz(R)
                qt = np.zeros_like(q)
                qt[:, 1:] = t
                blocks.append((q[:, 1:], 0.5 * _quat_multiply(qt, q)[:, 1:]))
            (a, a_prime), (b, b_prime) = blocks
            T = np.zeros((len(a), 6, 8))
            T[:, :3, 0] = T[:, 3:, 4] = a - b
            T[:, :3, 1:4] = T[:, 3:, 5:8] = _skew(a + b)
            T[:, 3:, 0] = a_prime - b_prime
            T[:, 3:, 1:4] = _skew(a_prime + b_prime)
            self._cache["daniilidis"] = np.swapaxes(T, 1, 2) @ T
        _, V = np.linalg.eigh(self._cache["daniilidis"][pairs].sum(axis=1))
        v7, v8 = V[:, :, 1], V[:, :, 0]  # OpenCV's 7th and 8th right singular vectors
        u1, v1, u2, v2 = v7[:, :4], v7[:, 4:], v8[:, :4], v8[:, 4:]

        def dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
            return np.sum(x * y, axis=1)

        a, b, c = dot(u1, v1), dot(u1, v2) + dot(u2, v1), dot(u2, v2)
        with np.errstate(invalid="ignore", divide="ignore"):
            root = np.sqrt(b * b - 4 * a * c)
            s1, s2 = (-b + root) / (2 * a), (-b - root) / (2 * a)
            sol1 = s1 * s1 * dot(u1, u1) + 2 * s1 * dot(u1, u2) + dot(u2, u2)
            sol2 = s2 * s2 * dot(u1, u1) + 2 * s2 * dot(u1, u2) + dot(u2, u2)
            first = sol1 > sol2
            s, val = np.where(first, s1, s2), np.where(first, sol1, sol2)
            lambda2 = np.sqrt(1.0 / val)
        dual = (s * lambda2)[:, None] * v7 + lambda2[:, None] * v8
        q, q_prime = dual[:, :4], dual[:, 4:]
        conj = q * np.array([1.0, -1.0, -1.0, -1.0])
        return _quat_to_matrix(q), 2 * _quat_multiply(q_prime, conj)[:, 1:]

    def solve(self, method: str, subsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """((m, 4, 4) X per subset, (m,) bool: a rotation could be read) for (m, s) sample indices."""
        pairs = self.pairs(np.asarray(subsets, dtype=int))
        if method == "andreff":
            R, t, ok = self.andreff(pairs)
        else:
            R, t = getattr(self, method)(pairs)
            ok = np.ones(len(R), dtype=bool)
        X = np.zeros((len(R), 4, 4))
        X[:, :3, :3], X[:, :3, 3], X[:, 3, 3] = R, t, 1.0
        return X, ok & np.all(np.isfinite(X), axis=(1, 2))


def leave_one_out_subsets(n: int) -> np.ndarray:
    """(n, n - 1) the sample indices of each fold, fold k leaving sample k out."""
    full = np.arange(n)
    return np.array([np.delete(full, k) for k in range(n)], dtype=int)


#: OpenCV's robot-world closed forms (``calibrateRobotWorldHandEye``: Shah, Li) computed here, for many subsets
#: at once: their equations are one block per sample, so a subset's are its samples' blocks.
SAMPLE_METHODS = ("shah", "li")
#: Every method computed here.
SUBSET_METHODS = PAIRWISE_METHODS + SAMPLE_METHODS


class SampleTerms:
    """Every sample's terms of the robot-world closed forms, computed once for any number of subsets.

    In OpenCV's notation: ``C`` (n, 4, 4) world-to-camera (T_camera_board), ``G`` (n, 4, 4) base-to-gripper
    (G of :mod:`calibration.model`). :meth:`solve` gives per subset base-to-world and gripper-to-camera."""

    def __init__(self, C: np.ndarray, G: np.ndarray) -> None:
        self.Rc, self.tc = C[:, :3, :3], C[:, :3, 3]
        self.Rg, self.tg = G[:, :3, :3], G[:, :3, 3]
        self._cache: dict[str, np.ndarray] = {}

    def shah(self, subsets: np.ndarray) -> tuple[np.ndarray, ...]:
        """Shah's Kronecker-product method: the rotations from the leading singular vectors of the sum of
        kron(R_gripper, R_camera) over the samples, then both translations by least squares."""
        n = len(self.Rc)
        if "shah" not in self._cache:
            self._cache["shah"] = np.einsum("iab,icd->iacbd", self.Rg, self.Rc).reshape(n, 9, 9)
        m, s = subsets.shape
        U, _, Vt = np.linalg.svd(self._cache["shah"][subsets].sum(axis=1))
        # RX(j, i) = vt(0, 3 i + j), RZ(j, i) = u(3 i + j, 0); the pair's common sign cancels in normalising.
        R_wb, ok_x = normalize_rotation(np.swapaxes(Vt[:, 0, :].reshape(m, 3, 3), 1, 2))
        R_gc, ok_z = normalize_rotation(np.swapaxes(U[:, :, 0].reshape(m, 3, 3), 1, 2))
        A = np.zeros((m, s, 3, 6))
        A[..., :3] = -self.Rc[subsets]
        A[..., 3:] = np.eye(3)
        b = self.tc[subsets] - np.einsum("mij,msj->msi", R_gc, self.tg[subsets])
        t = _lstsq(A.reshape(m, 3 * s, 6), b.reshape(m, 3 * s))
        return R_wb, t[:, :3], R_gc, t[:, 3:], ok_x & ok_z

    def li(self, subsets: np.ndarray) -> tuple[np.ndarray, ...]:
        """Li, Wang and Wu's method: both rotations (as 9 free entries each) and both translations from one
        linear system, 12 rows per sample, by least squares; the rotations then normalised."""
        n = len(self.Rc)
        if "li" not in self._cache:
            rows = np.zeros((n, 12, 25))
            eye = np.eye(3)
            rows[:, :9, :9] = np.einsum("iab,cd->iacbd", self.Rc, eye).reshape(n, 9, 9)
            rows[:, :9, 9:18] = np.einsum("ab,icd->iacbd", -eye, np.swapaxes(self.Rg, 1, 2)).reshape(n, 9, 9)
            rows[:, 9:, 9:18] = np.einsum("ab,id->iabd", eye, self.tg).reshape(n, 3, 9)
            rows[:, 9:, 18:21] = -self.Rc
            rows[:, 9:, 21:24] = eye
            rows[:, 9:, 24] = self.tc
            self._cache["li"] = rows
        m, s = subsets.shape
        rows = self._cache["li"][subsets]
        x = _lstsq(rows[..., :24].reshape(m, 12 * s, 24), rows[..., 24].reshape(m, 12 * s))
        R_wb, ok_x = normalize_rotation(x[:, :9].reshape(m, 3, 3))
        R_gc, ok_z = normalize_rotation(x[:, 9:18].reshape(m, 3, 3))
        return R_wb, x[:, 18:21], R_gc, x[:, 21:24], ok_x & ok_z

    def solve(self, method: str, subsets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """((m, 4, 4) base-to-world, (m, 4, 4) gripper-to-camera, (m,) bool: rotations could be read) per
        subset ((m, s) sample indices)."""
        R_wb, t_wb, R_gc, t_gc, ok = getattr(self, method)(np.asarray(subsets, dtype=int))
        out = []
        for R, t in ((R_wb, t_wb), (R_gc, t_gc)):
            T = np.zeros((len(R), 4, 4))
            T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = R, t, 1.0
            out.append(T)
        return out[0], out[1], ok & np.all(np.isfinite(out[0]), axis=(1, 2)) & np.all(np.isfinite(out[1]), axis=(1, 2))
