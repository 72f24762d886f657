"""Torch backend for the Signed Distance Feature (``[torch]`` extra).

Forward kinematics, the grid transform and the TSDF lookup run as torch operations,
so a batch of grasps stays on one device (CPU or CUDA). The lookup is
:func:`torch.nn.functional.grid_sample` on the ``(1, 1, nx, ny, nz)`` volume with
``align_corners=True`` (voxel centres at the normalised coordinates -1 and +1) and
``padding_mode="border"`` (points outside the volume take the value of the nearest
boundary voxel: the paper's projection onto the grid), ``mode="bilinear"`` (trilinear
for 5-D input). It equals the numpy path to float32 rounding (tested to 1e-5 m).

Usage::

    tsdf = TorchSDF(sdf, device="cuda")
    kin = TorchHandKinematics(hand, device="cuda")
    d = signed_distance_feature_torch(kin, tsdf, T_object_hand, q)   # (B, G, H, W)
"""

from __future__ import annotations

import numpy as np

from ..errors import require_extra


def _torch():
    return require_extra("torch", "torch")


class TorchSDF:
    """A :class:`SignedDistanceField` on a torch device."""

    def __init__(self, sdf, device="cpu", dtype=None):
        torch = _torch()
        self.device = torch.device(device)
        self.dtype = dtype or torch.float32
        self.volume = torch.as_tensor(
            np.ascontiguousarray(sdf.values), dtype=self.dtype, device=self.device
        )[None, None]
        self.origin = torch.as_tensor(sdf.origin, dtype=self.dtype, device=self.device)
        shape = torch.as_tensor(sdf.shape, dtype=self.dtype, device=self.device)
        self.scale = 2.0 / ((shape - 1.0) * float(sdf.voxel_size))

    def query(self, points):
        """Trilinear TSDF values for ``points`` ``(..., 3)`` (object frame, metres)."""
        torch = _torch()
        p = torch.as_tensor(points, dtype=self.dtype, device=self.device)
        lead = p.shape[:-1]
        u = (p.reshape(-1, 3) - self.origin) * self.scale - 1.0
        # grid_sample's last coordinate order is (W, H, D) = (z, y, x) for our (x, y, z) volume
        grid = u.flip(-1).reshape(1, 1, 1, -1, 3)
        out = torch.nn.functional.grid_sample(
            self.volume, grid, mode="bilinear", padding_mode="border", align_corners=True
        )
        return out.reshape(lead)


class TorchHandKinematics:
    """Batched forward kinematics of a :class:`HandModel` and its grids in torch."""

    def __init__(self, hand, device="cpu", dtype=None):
        torch = _torch()
        self.hand = hand
        self.device = torch.device(device)
        self.dtype = dtype or torch.float64
        names = hand.link_names
        index = {n: i for i, n in enumerate(names)}
        joints = hand.joints
        # topological order: a joint after the joint that produces its parent link
        produced = {hand.root_link}
        order, remaining = [], list(range(len(joints)))
        while remaining:
            ready = [k for k in remaining if joints[k].parent in produced]
            for k in ready:
                produced.add(joints[k].child)
                order.append(k)
            remaining = [k for k in remaining if k not in ready]
        self.order = order
        self.parent = [index[joints[k].parent] for k in range(len(joints))]
        self.child = [index[joints[k].child] for k in range(len(joints))]
        self.types = [joints[k].type for k in range(len(joints))]

        def t(a):
            return torch.as_tensor(
                np.array(a, dtype=np.float64), dtype=self.dtype, device=self.device
            )

        self.origins = t(np.stack([j.origin for j in joints])) if joints else None
        self.axes = (
            t(np.stack([np.asarray(j.axis, float) / np.linalg.norm(j.axis) for j in joints]))
            if joints
            else None
        )
        self.jdof = torch.as_tensor([j.dof for j in joints], dtype=torch.long, device=self.device)
        self.mult = t([j.multiplier for j in joints])
        self.off = t([j.offset for j in joints])
        self.lower = t([j.lower for j in joints])
        self.upper = t([j.upper for j in joints])
        self.dof_lo = t(hand.dof_limits[:, 0])
        self.dof_hi = t(hand.dof_limits[:, 1])
        self.root = index[hand.root_link]
        self.T_hand_root = t(hand.T_hand_root)
        grids = hand.grids
        self.grid_links = torch.as_tensor(
            [g.link_index for g in grids], dtype=torch.long, device=self.device
        )
        self.grid_points = t(np.stack([g.points for g in grids])) if grids else None  # (G, H, W, 3)
        self.grid_normals = t(np.stack([g.normals for g in grids])) if grids else None

    def joint_positions(self, q):
        torch = _torch()
        q = torch.clamp(
            torch.as_tensor(q, dtype=self.dtype, device=self.device), self.dof_lo, self.dof_hi
        )
        if q.ndim == 1:
            q = q[None]
        driven = self.jdof >= 0
        qd = q[:, self.jdof.clamp(min=0)]
        jv = torch.where(driven, qd * self.mult + self.off, self.off.expand_as(qd))
        return torch.clamp(jv, self.lower, self.upper)

    def forward_kinematics(self, q):
        """``T_hand_link`` ``(B, n_links, 4, 4)`` for DOF values ``q`` ``(B, n_dof)``."""
        torch = _torch()
        jv = self.joint_positions(q)
        B = jv.shape[0]
        n_links = len(self.hand.link_names)
        T = [None] * n_links
        T[self.root] = self.T_hand_root.expand(B, 4, 4)
        eye = torch.eye(4, dtype=self.dtype, device=self.device)
        for k in self.order:
            A = T[self.parent[k]] @ self.origins[k]
            if self.types[k] == "revolute":
                a = self.axes[k]
                K = torch.zeros(3, 3, dtype=self.dtype, device=self.device)
                K[0, 1], K[0, 2], K[1, 0], K[1, 2], K[2, 0], K[2, 1] = (
                    -a[2],
                    a[1],
                    a[2],
                    -a[0],
                    -a[1],
                    a[0],
                )
                th = jv[:, k][:, None, None]
                R = eye[:3, :3] + torch.sin(th) * K + (1 - torch.cos(th)) * (K @ K)
                M = eye.repeat(B, 1, 1)
                M[:, :3, :3] = R
                T[self.child[k]] = A @ M
            elif self.types[k] == "prismatic":
                M = eye.repeat(B, 1, 1)
                M[:, :3, 3] = self.axes[k] * jv[:, k][:, None]
                T[self.child[k]] = A @ M
            else:
                T[self.child[k]] = A
        return torch.stack(T, dim=1)

    def grid_points_object(self, T_object_hand, q):
        """Grid points and normals ``(B, G, H, W, 3)`` in the object frame."""
        torch = _torch()
        T = torch.as_tensor(T_object_hand, dtype=self.dtype, device=self.device)
        if T.ndim == 2:
            T = T[None]
        fk = self.forward_kinematics(q)[:, self.grid_links]  # (Bq, G, 4, 4)
        To = T[:, None] @ fk
        R, t = To[..., :3, :3], To[..., :3, 3]
        p = torch.einsum("bgij,ghwj->bghwi", R, self.grid_points) + t[:, :, None, None, :]
        n = torch.einsum("bgij,ghwj->bghwi", R, self.grid_normals)
        return p, n


def signed_distance_feature_torch(kinematics, tsdf, T_object_hand, q):
    """Signed distance images ``(B, G, H, W)`` as a torch tensor on the backend's device.

    ``kinematics`` is a :class:`TorchHandKinematics` (or a HandModel, wrapped on the
    TSDF's device), ``tsdf`` a :class:`TorchSDF` (or a SignedDistanceField, moved to CPU).
    """
    if not isinstance(tsdf, TorchSDF):
        tsdf = TorchSDF(tsdf)
    if not isinstance(kinematics, TorchHandKinematics):
        kinematics = TorchHandKinematics(kinematics, device=tsdf.device)
    p, _ = kinematics.grid_points_object(T_object_hand, q)
    return tsdf.query(p.to(tsdf.dtype))
