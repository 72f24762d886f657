"""``nearcontact hand``: list, show and check hand models.

    nearcontact hand list
    nearcontact hand show NAME_OR_FILE [--grids SPEC] [--q Q ...] --png out.png
    nearcontact hand check NAME_OR_FILE [--grids SPEC]

``show`` draws the links posed at ``q`` (default: the open configuration) with their grid
points and normals, headless (matplotlib Agg), in the hand frame. ``check`` loads and
validates the model and prints its DOFs, couplings, links, grids and span.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from ..errors import ConfigurationError


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("hand", help="list, show and check hand models")
    sub = p.add_subparsers(dest="hand_command", metavar="ACTION")
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])

    pl = sub.add_parser("list", help="list the built-in hands")
    pl.set_defaults(func=_cmd_list)

    ps = sub.add_parser("show", help="draw a hand, its grid points and normals to a PNG")
    ps.add_argument("hand", metavar="NAME_OR_FILE", help="built-in name or .urdf/.xml/.mjcf file")
    ps.add_argument("--grids", metavar="SPEC", help="grid spec (.toml/.yaml)")
    ps.add_argument(
        "--q", nargs="+", type=float, metavar="Q", help="configuration, one value per DOF"
    )
    ps.add_argument("--png", required=True, metavar="OUT", help="output PNG path")
    ps.add_argument("--normal-length", type=float, default=0.01, help="metres (default 0.01)")
    ps.add_argument("--strict", action="store_true", help="refuse q outside the limits")
    ps.set_defaults(func=_cmd_show)

    pc = sub.add_parser("check", help="load, validate and summarise a hand model")
    pc.add_argument("hand", metavar="NAME_OR_FILE", help="built-in name or .urdf/.xml/.mjcf file")
    pc.add_argument("--grids", metavar="SPEC", help="grid spec (.toml/.yaml)")
    pc.set_defaults(func=_cmd_check)
    return p


def _cmd_list(args) -> int:
    from .loading import hand_names, load_hand

    for name in hand_names():
        h = load_hand(name)
        print(
            f"{name}\t{h.n_dof} DOF\t{h.n_links} links\t{len(h.grids)} grids\tspan {h.span:.3f} m"
        )
    return 0


def _cmd_check(args) -> int:
    from .loading import load_hand

    hand = load_hand(args.hand, grids=args.grids)
    print(hand.describe())
    return 0


def _cmd_show(args) -> int:
    from .loading import load_hand

    hand = load_hand(args.hand, grids=args.grids)
    q = hand.open_configuration() if args.q is None else np.asarray(args.q, dtype=float)
    if q.shape != (hand.n_dof,):
        raise ConfigurationError(
            f"--q needs {hand.n_dof} values ({', '.join(hand.dof_names)}), got {q.size}"
        )
    render_hand_png(hand, q, args.png, normal_length=args.normal_length, strict=args.strict)
    print(f"wrote {args.png}", file=sys.stderr)
    return 0


def render_hand_png(hand, q, path, *, normal_length: float = 0.01, strict: bool = False) -> None:
    """Draw ``hand`` at ``q`` ``(n_dof,)`` in the hand frame, with grids, to PNG ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    T = hand.forward_kinematics(q, strict=strict)[0]
    fig = plt.figure(figsize=(7, 7), dpi=100)
    ax = fig.add_subplot(projection="3d")
    pts_all = []
    for i, link in enumerate(hand.links):
        if link.mesh is None or len(link.mesh.faces) == 0:
            continue
        V = np.asarray(link.mesh.vertices) @ T[i, :3, :3].T + T[i, :3, 3]
        pts_all.append(V)
        ax.add_collection3d(
            Poly3DCollection(
                V[np.asarray(link.mesh.faces)],
                facecolor=(0.7, 0.7, 0.75, 0.35),
                edgecolor=(0.3, 0.3, 0.35, 0.15),
                linewidth=0.2,
            )
        )
    if hand.grids:
        P, N = hand.grid_points(np.eye(4), q, strict=strict)
        valid = hand.grid_valid
        cmap = plt.get_cmap("tab20")
        for g in range(P.shape[1]):
            p = P[0, g][valid[g]]
            n = N[0, g][valid[g]]
            ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=1.5, color=cmap(g % 20))
            step = max(1, len(p) // 50)
            ax.quiver(
                p[::step, 0], p[::step, 1], p[::step, 2],
                n[::step, 0], n[::step, 1], n[::step, 2],
                length=normal_length, color=cmap(g % 20), linewidth=0.5,
            )  # fmt: skip
            pts_all.append(p)
    if pts_all:
        allp = np.concatenate(pts_all)
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        c, r = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-3)
        ax.set_xlim(c[0] - r, c[0] + r)
        ax.set_ylim(c[1] - r, c[1] + r)
        ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(f"{hand.name}: {len(hand.grids)} grids, hand frame")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
