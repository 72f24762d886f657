"""``nearcontact shake``: one physical shake trial in MuJoCo (see :mod:`.physics`).

Examples::

    nearcontact shake --hand barrett --object cylinder-m
    nearcontact shake --hand pr2 --object box-m --pose 0.095 0 0 0 -1.5708 0 --json
    nearcontact shake --hand barrett --object cube-l --grasp 17 --frames strip.png

Without ``--pose`` the grasp is one of the paper's IV-B.2 set for that hand and object
(:func:`~nearcontact.grasp.paper_grasps.paper_grasp_set`): ``--grasp`` indexes it (default:
the centred, nominal-orientation pose). ``--pose x y z roll pitch yaw`` gives ``T_object_hand``
directly (metres, radians, roll-pitch-yaw of :mod:`nearcontact.conventions`).

Rendering is optional and headless: ``--video out.mp4`` (or ``.gif``) and ``--frames
out.png`` use MuJoCo's offscreen renderer when a GL backend works (``MUJOCO_GL=egl`` is
tried first, then ``osmesa``); without one ``--frames`` falls back to a matplotlib strip of
the object and hand heights, slip and contact count over time, and ``--video`` fails with
a message.
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np

from ..errors import GraspError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "shake",
        help="run one MuJoCo shake trial (close, lift, shake) and report the outcome",
        description=__doc__.split("Examples::")[0].strip(),
    )
    p.add_argument("--hand", default="barrett", help="built-in hand name or model file")
    p.add_argument("--object", default="cylinder-m", help="shape name or mesh file")
    p.add_argument(
        "--pose",
        nargs=6,
        type=float,
        metavar=("X", "Y", "Z", "ROLL", "PITCH", "YAW"),
        help="T_object_hand (metres, radians); default: a paper grasp",
    )
    p.add_argument(
        "--grasp",
        type=int,
        default=None,
        help="index into the paper grasp set of this hand and object "
        "(default: the centred nominal grasp)",
    )
    p.add_argument(
        "--approach",
        choices=("side", "top"),
        default="side",
        help="approach of the paper grasp set (default side)",
    )
    p.add_argument("--q0", nargs="+", type=float, help="pre-grasp DOF values (default: open)")
    p.add_argument("--duration", type=float, default=15.0, help="shake seconds (default 15)")
    p.add_argument("--lift", type=float, default=0.10, help="lift metres (default 0.10)")
    p.add_argument("--amplitude", type=float, default=0.5, help="wrist amplitude, rad (0.5)")
    p.add_argument("--frequency", type=float, default=0.5, help="wrist frequency, Hz (0.5)")
    p.add_argument(
        "--axis",
        default="approach",
        choices=("approach", "x", "y"),
        help="wrist rotation axis in the hand frame (default approach)",
    )
    p.add_argument("--mu", type=float, default=0.4, help="friction coefficient (0.4)")
    p.add_argument("--density", type=float, default=None, help="object density kg/m^3 (400)")
    p.add_argument("--grip-force", type=float, default=15.0, help="servo force limit, N (15)")
    p.add_argument("--timestep", type=float, default=0.004, help="physics step, s (0.004)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--noise-xyz", type=float, default=0.0, help="pose noise sigma, m")
    p.add_argument("--noise-rpy", type=float, default=0.0, help="pose noise sigma, rad")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--frames", metavar="PNG", help="write a strip of frames / plots")
    p.add_argument("--video", metavar="MP4", help="write a video (needs a GL backend)")
    p.set_defaults(func=run_shake)


def _pose_from_args(args, hand, mesh):
    from ..conventions import make_transform, rpy_to_matrix

    if args.pose is not None:
        x, y, z, r, pch, yw = args.pose
        return make_transform(rpy_to_matrix([r, pch, yw]), [x, y, z]), "--pose"
    from .paper_grasps import paper_grasp_set

    gs = paper_grasp_set(hand, {args.object: mesh}, approach=args.approach, q0=args.q0)
    k = args.grasp
    if k is None:
        centre = (gs.metadata["n_lateral"] // 2) * gs.metadata["n_depth"]
        k = [
            i
            for i, (t, o) in enumerate(zip(gs.translation_index, gs.orientation, strict=False))
            if t == centre and o == "nominal"
        ][0]
    if not 0 <= k < len(gs):
        raise GraspError(f"--grasp {k} out of range [0, {len(gs)})")
    return gs.T_object_hand[k], f"paper grasp {gs.labels[k]}"


def choose_gl_backend() -> str | None:
    """Pick a working MuJoCo GL backend (``MUJOCO_GL``) before mujoco is imported.

    Probes EGL then OSMesa in a subprocess (a failing GL backend can abort the process);
    sets ``MUJOCO_GL`` and returns the name, or None when none works or mujoco is already
    imported with another backend.
    """
    import subprocess

    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    if "mujoco" in sys.modules:
        return None
    probe = (
        "import mujoco; m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom "
        "type=\\'sphere\\' size=\\'0.1\\'/></worldbody></mujoco>'); "
        "r = mujoco.Renderer(m, 16, 16); d = mujoco.MjData(m); mujoco.mj_forward(m, d); "
        "r.update_scene(d); r.render()"
    )
    for backend in ("egl", "osmesa"):
        env = dict(os.environ, MUJOCO_GL=backend)
        try:
            ok = (
                subprocess.run(
                    [sys.executable, "-c", probe], env=env, capture_output=True, timeout=60
                ).returncode
                == 0
            )
        except Exception:
            ok = False
        if ok:
            os.environ["MUJOCO_GL"] = backend
            return backend
    return None


def run_shake(args) -> int:
    from .. import load_hand, load_object

    gl = choose_gl_backend() if (args.frames or args.video) else None
    from .physics import DEFAULT_DENSITY, build_scene, shake_test

    hand = load_hand(args.hand)
    mesh = load_object(args.object)
    T, source = _pose_from_args(args, hand, mesh)
    scene = build_scene(
        hand,
        mesh,
        T,
        args.q0,
        mu=args.mu,
        density=DEFAULT_DENSITY if args.density is None else args.density,
        timestep=args.timestep,
        grip_force=args.grip_force,
    )
    result = shake_test(
        hand,
        mesh,
        T,
        args.q0,
        lift=args.lift,
        duration=args.duration,
        amplitude=args.amplitude,
        frequency=args.frequency,
        shake_axis=args.axis,
        seed=args.seed,
        noise_xyz=args.noise_xyz,
        noise_rpy=args.noise_rpy,
        mu=args.mu,
        density=DEFAULT_DENSITY if args.density is None else args.density,
        timestep=args.timestep,
        grip_force=args.grip_force,
        record_hz=30.0 if (args.frames or args.video) else 10.0,
    )
    if args.json:
        out = result.as_dict()
        out.update(hand=hand.name, object=args.object, pose_source=source)
        print(json.dumps(out, indent=2, default=float))
    else:
        print(f"hand {hand.name}, object {args.object}, {source}")
        print(result.summary())
    if args.frames:
        how = write_frames(scene, result, args.frames, render=gl is not None)
        print(f"frames written to {args.frames} ({how})", file=sys.stderr)
    if args.video:
        if gl is None:
            raise GraspError(
                "no GL backend for MuJoCo's offscreen renderer (tried EGL and "
                "OSMesa); use --frames for a matplotlib strip"
            )
        write_video(scene, result, args.video)
        print(f"video written to {args.video}", file=sys.stderr)
    return 0 if result.success else 3


# --------------------------------------------------------------------------- rendering
def _renderer(model, width=320, height=240):
    """A mujoco.Renderer, or None when the GL backend chosen at import does not work."""
    try:
        import mujoco

        return mujoco.Renderer(model, height, width)
    except Exception:
        return None


def _render_states(scene, result, n_frames=None, width=320, height=240):
    import mujoco

    tr = result.trajectory
    if tr is None or not len(tr["t"]):
        raise GraspError("the trial recorded no trajectory to render")
    r = _renderer(scene.model, width, height)
    if r is None:
        return None
    d = mujoco.MjData(scene.model)
    idx = (
        np.arange(len(tr["t"]))
        if n_frames is None
        else np.linspace(0, len(tr["t"]) - 1, n_frames).astype(int)
    )
    cam = mujoco.MjvCamera()
    cam.lookat[:] = scene.T_world_object0[:3, 3] + [0, 0, 0.08]
    cam.distance, cam.azimuth, cam.elevation = 0.6, 135.0, -20.0
    frames = []
    for i in idx:
        d.qpos[:] = tr["qpos"][i]
        mujoco.mj_forward(scene.model, d)
        r.update_scene(d, camera=cam)
        frames.append(r.render().copy())
    r.close()
    return idx, frames


def write_frames(scene, result, path, n_frames: int = 6, render: bool = True) -> str:
    """Write a PNG strip: rendered frames when a GL backend works, else matplotlib plots.

    Returns a word saying which (``"rendered"`` or ``"plotted"``).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rendered = _render_states(scene, result, n_frames) if render else None
    tr = result.trajectory
    if rendered is not None:
        idx, frames = rendered
        fig, axes = plt.subplots(1, len(frames), figsize=(3 * len(frames), 2.6))
        for ax, i, im in zip(np.atleast_1d(axes), idx, frames, strict=False):
            ax.imshow(im)
            ax.set_title(f"t = {tr['t'][i]:.1f} s")
            ax.axis("off")
        how = "rendered"
    else:
        fig, axes = plt.subplots(1, 3, figsize=(12, 3))
        t = tr["t"]
        axes[0].plot(t, tr["object_pos"][:, 2], label="object COM z")
        axes[0].plot(t, tr["hand_pos"][:, 2], label="palm z")
        axes[0].set_ylabel("height (m)")
        axes[0].legend()
        rel = np.linalg.norm(tr["object_pos"] - tr["hand_pos"], axis=1)
        axes[1].plot(t, rel)
        axes[1].set_ylabel("object-palm distance (m)")
        axes[2].plot(t, tr["contacts"])
        axes[2].set_ylabel("hand-object contacts")
        for ax in axes:
            ax.set_xlabel("t (s)")
        how = "plotted"
    fig.suptitle(f"{'SUCCESS' if result.success else 'FAILURE'} ({result.reason})")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return how


def write_video(scene, result, path, fps: int = 30) -> None:
    """Write the trial as a video (``.mp4`` needs imageio-ffmpeg; ``.gif`` works with imageio)."""
    rendered = _render_states(scene, result)
    if rendered is None:
        raise GraspError(
            "no GL backend for MuJoCo's offscreen renderer (tried EGL and OSMesa); "
            "use --frames for a matplotlib strip"
        )
    try:
        import imageio.v2 as imageio
    except ImportError as exc:
        raise GraspError(
            "writing a video needs imageio (pip install imageio imageio-ffmpeg)"
        ) from exc
    _, frames = rendered
    try:
        imageio.mimsave(path, frames, fps=fps) if not str(path).endswith(
            ".gif"
        ) else imageio.mimsave(path, frames, duration=1.0 / fps)
    except Exception as exc:
        raise GraspError(f"could not write the video '{path}': {exc}") from exc
