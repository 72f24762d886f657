# paper: the counts of Section IV-A. 3 hands x 15 objects (5 fundamental shapes x 3
# sizes), one nominal grasp per object, 20 translations x 64 orientations = 1,280
# pose variations + 150 joint variations (Barrett, Shadow; the PR2 has no joint
# noise in the paper) = 1,430 variations per grasp, each labelled with its family's
# expected epsilon (mean, variance over the variations).
name: paper
seed: 0
hands: [barrett, pr2, shadow]
objects: [cube-s, cube-m, cube-l, cylinder-s, cylinder-m, cylinder-l, cone-s, cone-m, cone-l,
          sphere-s, sphere-m, sphere-l, ellipsoid-s, ellipsoid-m, ellipsoid-l]
grasps: {per_object: 1}
noise: {n_translations: 20, n_orientations: 64, n_joint: 150, sigma_rpy: 0.1, sigma_joint: 0.1,
        translation_sigma_fraction: 0.02}
features: {sdf: true, wedge: true, orientation: false, n_rays: 30}
# contact auto: GraspIt!'s contact types per link (the PR2's rubber pads are soft contacts
# with rubber-on-wood friction; the Barrett and Shadow labels are those of contact hard)
label: {mode: per_family, k: 16, convention: graspit, mu: 0.4, n_edges: 8, norm: L1, contact: auto}
shard: {grasps: 1, batch: 64, compression: gzip}
physics: {enabled: false}
