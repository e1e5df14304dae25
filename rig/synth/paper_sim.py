"""The paper's simulation (§4.1) and the point-level synthetic views it is made of.

Camera (the paper's): 768×576 px, Cx = 380, Cy = 280, fx = 850, fy = 800, γ = 0.1,
(k1, k2, p1, p2) = (0.2, 0.1, 0.001, 0.002); chessboard of 7×10 = 70 inner corners with
2.5 cm squares; random visible board poses; Gaussian corner noise of 0–2 px; 2–20 images;
100 trials per setting.  Figures 2 and 3 of the paper plot the parameter errors against the
number of images and against the noise; ``rig experiment paper-sim`` redraws them for
mao2004, zhang2000 and OpenCV's ``calibrateCamera`` side by side.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibration import CalibrationError, CameraModel, calibrate_camera
from calibration.board_warp import board_extent, warp_basis
from calibration.poses import rotation_from_rvec, rvec_from_rotation
from rig.io.atomic import OutputSet, atomic_write

#: The paper's §4.1 simulated camera, with its skew γ = 0.1 (:func:`rig.synth.render.default_rig`
#: puts the same camera without skew on the left of the synthetic stereo rig).
PAPER_CAMERA = CameraModel(850.0, 800.0, 380.0, 280.0, dist=(0.2, 0.1, 0.001, 0.002),
                           skew=0.1, image_size=(768, 576))
#: A wide-angle camera for robustness tests (strong barrel distortion).
WIDE_CAMERA = CameraModel(420.0, 421.0, 390.0, 285.0, dist=(-0.42, 0.18, 0.0008, -0.0006),
                          skew=0.0, image_size=(768, 576))


def chessboard_points(cols: int = 10, rows: int = 7, square: float = 0.025) -> np.ndarray:
    """Inner corners of a chessboard on z = 0, row by row, shape (cols·rows, 3), metres."""
    i, j = np.meshgrid(np.arange(cols), np.arange(rows))
    return np.column_stack([i.ravel() * square, j.ravel() * square, np.zeros(i.size)])


def random_camera_board_poses(camera: CameraModel, X_board: np.ndarray, n_views: int,
                       rng: np.random.Generator, tilt_deg=(10.0, 50.0), margin: float = 10.0,
                       fill=(0.25, 0.65)):
    """Random board poses ``T_cam_board`` with every point visible.

    The board centre is placed on a random ray inside the image, at a distance where the
    board spans ``fill`` of the image width; the board is tilted by a random angle in
    ``tilt_deg`` about a random axis in its plane and spun by a random angle about its
    normal.

    Returns
    -------
    rvecs, tvecs : array, shape (n_views, 3)
    """
    w, h = camera.image_size
    centre = X_board.mean(axis=0)
    extent = np.ptp(X_board[:, :2], axis=0).max()
    rvecs, tvecs = [], []
    tries = 0
    while len(rvecs) < n_views:
        tries += 1
        if tries > 1000 * n_views:
            raise RuntimeError("could not place the board fully inside the image")
        tilt = np.deg2rad(rng.uniform(*tilt_deg))
        phi = rng.uniform(0, 2 * np.pi)
        axis = np.array([np.cos(phi), np.sin(phi), 0.0])
        spin = rng.uniform(-np.pi / 6, np.pi / 6)
        R = rotation_from_rvec(axis * tilt) @ rotation_from_rvec(np.array([0, 0, spin]))
        # board facing the camera: its z axis points away from the camera
        dist = camera.fx * extent / (rng.uniform(*fill) * w)
        uv_c = np.array([rng.uniform(0.3, 0.7) * w, rng.uniform(0.3, 0.7) * h])
        ray = camera.rays(uv_c)
        t = ray * dist / ray[2] - R @ centre
        Xc = X_board @ R.T + t
        if np.any(Xc[:, 2] <= 0.05):
            continue
        uv = camera.project(Xc)
        if (uv.min(axis=0) < margin).any() or uv[:, 0].max() > w - margin or \
                uv[:, 1].max() > h - margin:
            continue
        rvecs.append(rvec_from_rotation(R))
        tvecs.append(t)
    return np.array(rvecs), np.array(tvecs)


def simulate_views(camera: CameraModel, n_views: int, noise: float, rng: np.random.Generator,
                   X_board: np.ndarray | None = None, warp=None):
    """Noisy synthetic correspondences of ``n_views`` random views.

    ``warp`` = ``(c_x, c_y)`` (board units) bends the true board as
    :mod:`calibration.board_warp` models it (over the extent of ``X_board``); the object
    points returned stay flat, as a user gives them.

    Returns
    -------
    object_points : list of (N, 3) arrays
    image_points : list of (N, 2) arrays
    rvecs, tvecs : arrays, shape (n_views, 3)
        The true poses.
    """
    X = chessboard_points() if X_board is None else X_board
    rvecs, tvecs = random_camera_board_poses(camera, X, n_views, rng)
    X_true = X.copy()
    if warp is not None:
        X_true[:, 2] += warp_basis(X, board_extent(X)) @ np.asarray(warp, float)
    obj, img = [], []
    for rv, tv in zip(rvecs, tvecs, strict=True):
        uv = camera.project_points(X_true, rv, tv)
        obj.append(X.copy())
        img.append(uv + rng.normal(0.0, noise, uv.shape) if noise > 0 else uv)
    return obj, img, rvecs, tvecs


def opencv_calibrate(obj, img, image_size):
    """``cv2.calibrateCamera(flags=CALIB_FIX_K3)``: (CameraModel, iterations unknown)."""
    import cv2

    o = [np.asarray(X, np.float32) for X in obj]
    i = [np.asarray(u, np.float32) for u in img]
    _, K, d, *_ = cv2.calibrateCamera(o, i, tuple(image_size), None, None,
                                      flags=cv2.CALIB_FIX_K3)
    return CameraModel.from_opencv(K, d.ravel(), image_size)


PARAMS = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")


@dataclass
class SimRow:
    sweep: str  # "images" (Fig. 2) or "noise" (Fig. 3)
    method: str
    n_images: int
    noise: float
    trial: int
    errors: dict
    init_errors: dict
    iterations: int
    ok: bool


def _errors(cam: CameraModel, truth: CameraModel) -> dict:
    p, t = cam.params, truth.params
    idx = {"fx": 0, "fy": 1, "cx": 2, "cy": 3, "k1": 5, "k2": 6, "p1": 7, "p2": 8}
    return {k: float(abs(p[i] - t[i])) for k, i in idx.items()}


def run_paper_sim(out_dir: Path, trials: int = 100, n_images=range(2, 21, 2),
                  noises=(0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0),
                  noise_at_images: int = 10, images_at_noise: float = 0.5, seed: int = 0,
                  methods=("mao2004", "zhang2000", "opencv"), progress: bool = True):
    """Rerun §4.1: errors against the number of images (Fig. 2) and the noise (Fig. 3).

    Writes ``paper_sim.csv`` (one row per method, setting and trial) and
    ``fig2_images.png`` / ``fig3_noise.png`` into ``out_dir``.

    Returns
    -------
    rows : list of SimRow
    summary : dict
        Per method: median stage-1 (initial) error of fx and median stage-2 iterations.
    """
    from tqdm import tqdm

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    settings = ([("images", n, images_at_noise) for n in n_images]
                + [("noise", noise_at_images, s) for s in noises])
    rows: list[SimRow] = []
    truth = PAPER_CAMERA
    bar = tqdm(total=len(settings) * trials, desc="paper-sim", disable=not progress,
               unit="trial")
    import cv2

    for sweep, n, s in settings:
        for trial in range(trials):
            obj, img, *_ = simulate_views(truth, n, s, rng)
            for m in methods:
                try:
                    if m == "opencv":
                        cam = opencv_calibrate(obj, img, truth.image_size)
                        rows.append(SimRow(sweep, m, n, s, trial, _errors(cam, truth), {}, -1,
                                           True))
                    else:
                        # the paper's model: a flat board (as the OpenCV peer's)
                        r = calibrate_camera(obj, img, truth.image_size, model=m,
                                             flat_board=True)
                        rows.append(SimRow(sweep, m, n, s, trial, _errors(r.camera, truth),
                                           _errors(r.stage1, truth), r.nit, True))
                except (CalibrationError, np.linalg.LinAlgError, cv2.error):
                    # counted as a failure of that method at that setting (in the CSV)
                    rows.append(SimRow(sweep, m, n, s, trial, {k: np.nan for k in PARAMS}, {},
                                       -1, False))
            bar.update(1)
    bar.close()
    with OutputSet() as outputs:  # the CSV and both figures are replaced together, or none
        _write_csv(outputs.path(out_dir / "paper_sim.csv", make_parents=True), rows)
        _plot(outputs, out_dir, rows, n_images, noises, noise_at_images, images_at_noise)
    summary = {}
    for m in methods:
        mr = [r for r in rows if r.method == m and r.ok]
        summary[m] = {
            "failures": sum(1 for r in rows if r.method == m and not r.ok),
            "median_init_fx_error": float(np.median([r.init_errors["fx"] for r in mr]))
            if mr and mr[0].init_errors else None,
            "median_iterations": float(np.median([r.iterations for r in mr]))
            if mr and mr[0].iterations >= 0 else None,
        }
    return rows, summary


def _write_csv(path: Path, rows):
    with atomic_write(path, newline="") as f:
        w = csv.writer(f)
        w.writerow(["sweep", "method", "n_images", "noise_px", "trial", "ok", "iterations",
                    *[f"err_{p}" for p in PARAMS], *[f"init_err_{p}" for p in PARAMS]])
        for r in rows:
            w.writerow([r.sweep, r.method, r.n_images, r.noise, r.trial, int(r.ok),
                        r.iterations, *[r.errors.get(p, np.nan) for p in PARAMS],
                        *[r.init_errors.get(p, "") for p in PARAMS]])


def _plot(outputs: OutputSet, out_dir, rows, n_images, noises, noise_at_images,
          images_at_noise):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = sorted({r.method for r in rows})
    for fname, xs, key, sweep, fixed, label in (
        ("fig2_images.png", list(n_images), "n_images", "images", ("noise", images_at_noise),
         "number of images"),
        ("fig3_noise.png", list(noises), "noise", "noise", ("n_images", noise_at_images),
         "noise (px)"),
    ):
        fig, axes = plt.subplots(2, 4, figsize=(14, 6.5), sharex=True)
        for ax, p in zip(axes.ravel(), PARAMS, strict=True):
            for m in methods:
                ys = []
                for x in xs:
                    e = [r.errors[p] for r in rows if r.method == m and r.ok
                         and r.sweep == sweep and getattr(r, key) == x]
                    ys.append(np.sqrt(np.mean(np.square(e))) if e else np.nan)
                # mao2004 and OpenCV fit the same model and land on the same optimum: draw
                # OpenCV dashed on top so that both stay visible
                style = {"opencv": dict(ls="--", marker="x", ms=5, lw=1.2)}.get(
                    m, dict(ls="-", marker="o", ms=3, lw=1.8))
                ax.plot(xs, ys, label=m, **style)
            ax.set_title(f"{p} RMS error")
            ax.set_yscale("log")
            ax.grid(alpha=0.3)
        for ax in axes[1]:
            ax.set_xlabel(label)
        axes[0, 0].legend()
        fig.suptitle(f"Paper §4.1 simulation — error vs {label} "
                     f"({fixed[0]} = {fixed[1]})")
        fig.tight_layout()
        fig.savefig(outputs.path(out_dir / fname, make_parents=True), dpi=90, format="png")
        plt.close(fig)


def off_axis_views(camera: CameraModel, rng: np.random.Generator, n_views: int,
                   max_off_axis_deg: float = 75.0, min_off_axis_deg: float = 0.0,
                   distance: tuple[float, float] = (0.15, 0.35), tilt_deg: float = 30.0):
    """Board points and their noiseless pixels in a wide camera, boards ``min_off_axis_deg``
    to ``max_off_axis_deg`` off-axis (centres uniform over that ring of the disc of
    directions, ``distance`` m away, each facing the camera then tilted by about
    ``tilt_deg``; a 10 × 7 board of 25 mm squares), every point in front of the camera and
    inside the image.

    Returns
    -------
    object_points, image_points : lists of (N, 3) and (N, 2) arrays
    """
    X = chessboard_points(10, 7, 0.025)
    X_c = X - X.mean(axis=0)
    w, h = camera.image_size
    obj, img = [], []
    while len(obj) < n_views:
        lo, hi = (np.deg2rad(a) ** 2 for a in (min_off_axis_deg, max_off_axis_deg))
        theta = np.sqrt(rng.uniform(lo, hi))  # uniform over the disc's ring
        phi = rng.uniform(0, 2 * np.pi)
        d = np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
        dist = rng.uniform(*distance)
        # the board faces the camera (its z axis along the ray), then tilts by up to 30°
        z = d
        x = np.cross([0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        R_face = np.column_stack([x, np.cross(z, x), z])
        tilt = rotation_from_rvec(rng.normal(size=3) * np.deg2rad(tilt_deg) / np.sqrt(3))
        R = R_face @ tilt
        X_cam = X_c @ R.T + d * dist
        if X_cam[:, 2].min() < 0.02:
            continue
        uv = camera.project(X_cam)
        if uv.min() < 3 or (uv > np.array([w, h]) - 4).any():
            continue
        obj.append(X.copy())
        img.append(uv)
    return obj, img
