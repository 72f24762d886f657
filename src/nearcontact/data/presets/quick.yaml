# quick: a small dataset of all three hands in about two minutes on 2 CPU cores.
# Used by `nearcontact reproduce --preset quick`; same protocol as `paper`, fewer counts.
name: quick
seed: 0
hands: [barrett, pr2, shadow]
objects: [cube-m, cylinder-m, cone-m, sphere-m, ellipsoid-m]
grasps: {per_object: 4}
noise: {n_translations: 4, n_orientations: 8, n_joint: 8}
features: {sdf: true, wedge: true, orientation: false, n_rays: 30}
label: {mode: per_family, k: 8, convention: graspit, mu: 0.4, n_edges: 8, norm: L1}
shard: {grasps: 2, batch: 64, compression: gzip}
physics: {enabled: false}
