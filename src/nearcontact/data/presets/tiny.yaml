# tiny: the test preset (seconds): one hand, two shapes, two nominal grasps per object.
name: tiny
seed: 7
hands: [pr2]
objects: [cube-s, cylinder-s]
grasps: {per_object: 2}
noise: {n_translations: 2, n_orientations: 2, n_joint: 0}
features: {sdf: true, wedge: true, orientation: false, n_rays: 30}
label: {mode: per_family, k: 3, convention: graspit, mu: 0.4, n_edges: 8, norm: L1}
shard: {grasps: 1, batch: 16, compression: gzip}
physics: {enabled: false}
