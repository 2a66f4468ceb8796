"""Scan-to-map registration with small_gicp and a covariance derived from the fit.

The local map is the union of the most recent keyframe clouds, each stored in its
keyframe's body frame and placed with the keyframe's current pose estimate when the
map is rebuilt (so graph corrections move the map). A deskewed scan is voxel
downsampled and aligned to the map with GICP (platform-notes.md section 7: the
preprocessed-cloud overload of ``small_gicp.align``).

Covariance. small_gicp minimises ``E = 1/2 sum r_iᵀ W_i r_i`` over a right
perturbation ``T exp(xi)`` with ``xi = [rotation, translation]`` -- GTSAM's Pose3
tangent order, in the body frame -- and returns the Gauss-Newton Hessian ``H`` at
the optimum. Its per-point covariances are shape-only (regularised planes), so ``H``
is known only up to scale; the a-posteriori variance factor fixes that:

    s^2 = 2 E / (3 n - 6),     Sigma = kappa * s^2 H^-1,

with ``n`` the inlier count. ``kappa`` (``inflation``) accounts for what the model
does not: correlated errors between neighbouring points and map error. Its default
is measured by the NEES test in tests/slam. A weak direction (corridor, few
points) shows up as a small eigenvalue of ``H`` and so as a large variance.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import small_gicp

FloatArray = npt.NDArray[np.float64]


class RegistrationError(RuntimeError):
    """Registration could not be attempted or its result is unusable."""


@dataclass(frozen=True)
class RegistrationConfig:
    """Tuning of the scan-to-map step (defaults suit a VLP-16 indoors/outdoors)."""

    map_resolution: float = 0.3
    num_neighbors: int = 10
    max_correspondence_distance: float = 1.0
    max_iterations: int = 20
    #: One thread: OpenMP workers spin while waiting, which costs CPU time on a loaded
    #: 2-core machine for little wall-time gain at these cloud sizes.
    num_threads: int = 1
    local_map_keyframes: int = 8
    min_points: int = 100
    min_inlier_fraction: float = 0.3
    inflation: float = 4.0
    min_rotation_sigma: float = 1e-4
    min_translation_sigma: float = 1e-3


@dataclass(frozen=True)
class RegistrationResult:
    """A converged alignment: ``T_map_body`` and its 6x6 body-tangent covariance
    (``[rx, ry, rz, tx, ty, tz]``, GTSAM Pose3 order)."""

    T_map_body: FloatArray
    covariance: FloatArray
    inliers: int
    source_points: int
    iterations: int
    variance_factor: float


def downsample(points: FloatArray, resolution: float, num_threads: int = 2) -> FloatArray:
    """Voxel-grid downsampling (one centroid per voxel)."""
    if points.shape[0] == 0:
        return np.zeros((0, 3))
    cloud = small_gicp.voxelgrid_sampling(
        np.ascontiguousarray(points, dtype=np.float64), resolution, num_threads=num_threads
    )
    return np.asarray(cloud.points())[:, :3].copy()


def covariance_from_fit(
    H: FloatArray, error: float, inliers: int, config: RegistrationConfig
) -> FloatArray:
    """``kappa * s^2 H^-1`` with floors on the standard deviations (module docstring)."""
    H = 0.5 * (np.asarray(H, dtype=float) + np.asarray(H, dtype=float).T)
    dof = max(3 * inliers - 6, 1)
    s2 = max(2.0 * float(error) / dof, 1e-12)
    eigval, eigvec = np.linalg.eigh(H)
    if eigval.max() <= 0.0:
        raise RegistrationError("registration Hessian is not positive definite")
    eigval = np.maximum(eigval, eigval.max() * 1e-12)
    cov = config.inflation * s2 * (eigvec / eigval) @ eigvec.T
    floor = np.array([config.min_rotation_sigma] * 3 + [config.min_translation_sigma] * 3)
    return 0.5 * (cov + cov.T) + np.diag(floor**2)


class LocalMap:
    """Scan-to-map registration against the most recent keyframe clouds."""

    def __init__(self, config: RegistrationConfig | None = None) -> None:
        self.config = config or RegistrationConfig()
        self._keyframes: deque[tuple[int, FloatArray]] = deque(
            maxlen=self.config.local_map_keyframes
        )
        self._target: small_gicp.PointCloud | None = None
        self._tree: small_gicp.KdTree | None = None
        self._placed_with: dict[int, FloatArray] = {}

    @property
    def keyframe_ids(self) -> list[int]:
        return [kid for kid, _ in self._keyframes]

    @property
    def empty(self) -> bool:
        return not self._keyframes

    def add_keyframe(self, keyframe_id: int, points_body: FloatArray) -> None:
        """Store a keyframe cloud (body frame, already downsampled)."""
        self._keyframes.append((keyframe_id, np.asarray(points_body, dtype=float)))
        self._target = None

    def replace_keyframe(self, keyframe_id: int, points_body: FloatArray) -> None:
        """Swap a stored keyframe's cloud (e.g. re-deskewed with a better velocity)."""
        for i, (kid, _) in enumerate(self._keyframes):
            if kid == keyframe_id:
                self._keyframes[i] = (kid, np.asarray(points_body, dtype=float))
                self._target = None
                return
        raise KeyError(keyframe_id)

    def remove_keyframe(self, keyframe_id: int) -> None:
        """Drop a stored keyframe's cloud (``KeyError`` if it is not stored)."""
        for i, (kid, _) in enumerate(self._keyframes):
            if kid == keyframe_id:
                del self._keyframes[i]
                self._target = None
                return
        raise KeyError(keyframe_id)

    def rebuild(self, poses: dict[int, FloatArray], tolerance: float = 1e-3) -> None:
        """Place every stored keyframe with ``poses[id]`` (4x4 ``T_map_body``) and rebuild
        the target if a pose moved by more than ``tolerance`` since the last build."""
        if self._target is not None and all(
            kid in self._placed_with
            and np.abs(self._placed_with[kid] - poses[kid]).max() < tolerance
            for kid, _ in self._keyframes
        ):
            return
        clouds = []
        for kid, pts in self._keyframes:
            T = poses[kid]
            clouds.append(pts @ T[:3, :3].T + T[:3, 3])
        merged = np.concatenate(clouds) if clouds else np.zeros((0, 3))
        if merged.shape[0] < self.config.min_points:
            raise RegistrationError(f"local map has only {merged.shape[0]} points")
        self._target, self._tree = small_gicp.preprocess_points(
            merged,
            downsampling_resolution=self.config.map_resolution,
            num_neighbors=self.config.num_neighbors,
            num_threads=self.config.num_threads,
        )
        self._placed_with = {kid: poses[kid].copy() for kid, _ in self._keyframes}

    def register(self, points_body: FloatArray, T_init: FloatArray) -> RegistrationResult:
        """Align a downsampled body-frame scan to the map, starting from ``T_init``.

        Raises ``RegistrationError`` if the map is not built, the scan has too few
        points, GICP does not converge or too few points found a correspondence.
        """
        cfg = self.config
        if self._target is None or self._tree is None:
            raise RegistrationError("local map is not built")
        if points_body.shape[0] < cfg.min_points:
            raise RegistrationError(f"scan has only {points_body.shape[0]} points")
        # the caller downsampled the scan already: only covariances are estimated here
        source = small_gicp.PointCloud(np.ascontiguousarray(points_body, dtype=np.float64))
        small_gicp.estimate_covariances(
            source, num_neighbors=cfg.num_neighbors, num_threads=cfg.num_threads
        )
        n_source = source.size()
        if n_source < cfg.min_points:
            raise RegistrationError(f"scan has only {n_source} points after downsampling")
        res = small_gicp.align(
            self._target,
            source,
            self._tree,
            init_T_target_source=np.asarray(T_init, dtype=float),
            registration_type="GICP",
            max_correspondence_distance=cfg.max_correspondence_distance,
            num_threads=cfg.num_threads,
            max_iterations=cfg.max_iterations,
        )
        if not res.converged:
            raise RegistrationError(f"GICP did not converge in {res.iterations} iterations")
        if res.num_inliers < cfg.min_inlier_fraction * n_source:
            raise RegistrationError(f"only {res.num_inliers} of {n_source} points matched")
        cov = covariance_from_fit(np.asarray(res.H), res.error, res.num_inliers, cfg)
        dof = max(3 * res.num_inliers - 6, 1)
        return RegistrationResult(
            T_map_body=np.asarray(res.T_target_source, dtype=float).copy(),
            covariance=cov,
            inliers=int(res.num_inliers),
            source_points=int(n_source),
            iterations=int(res.iterations),
            variance_factor=2.0 * float(res.error) / dof,
        )
