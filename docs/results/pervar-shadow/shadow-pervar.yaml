# Shadow hand on the paper's 15 objects with per-variation labels: each variation is
# labelled with its own local expected epsilon (k = 8 more perturbations of it, same
# noise model), so the label varies within a grasp family and a variation's pose no
# longer names its label. More nominal grasps per object (8) than the paper's one, so
# that folds grouped by object train on 80 families instead of 10.
name: shadow-pervar
seed: 0
hands: [shadow]
objects: [cube-s, cube-m, cube-l, cylinder-s, cylinder-m, cylinder-l, cone-s, cone-m, cone-l,
          sphere-s, sphere-m, sphere-l, ellipsoid-s, ellipsoid-m, ellipsoid-l]
grasps: {per_object: 8}
noise: {n_translations: 4, n_orientations: 8, n_joint: 0, sigma_rpy: 0.1, sigma_joint: 0.1,
        translation_sigma_fraction: 0.02}
features: {sdf: true, wedge: true, orientation: false, n_rays: 30}
label: {mode: per_variation, k: 8, convention: graspit, mu: 0.4, n_edges: 8, norm: L1}
shard: {grasps: 2, batch: 64, compression: gzip}
physics: {enabled: false}
