# clao's thin-geometry scene: a picket fence of thin boxes (pickets 2 cm thick, 8 cm wide)
# on two rails before a wall, and grass whose blades are single triangles (no thickness at
# all; scenes/thin_grass.obj, written by bench/make_thin_grass.py). A depth buffer sees only
# the front of each, so screen-space AO must guess what lies behind: the held-out scene of
# bench/suite.yaml where thickness heuristics are tested. Needs no file outside the package.
name: thin
description: picket fence of thin boxes and grass blades as single triangles, before a wall
camera: {position: [0.3, 0.8, 2.1], look_at: [0.0, 0.4, -0.3], up: [0, 1, 0], fov_y: 50,
         near: 0.02, far: 100}
image: {width: 640, height: 360}
ao_radius: 0.5
objects:
  - {primitive: plane, name: ground, size: [20, 20], material: {albedo: [0.55, 0.6, 0.45]}}
  - primitive: plane
    name: wall
    size: [8, 4]
    transform: {rotate: [90, 0, 0], translate: [0, 2.0, -1.2]}
    material: {albedo: [0.8, 0.78, 0.72]}
  - primitive: box
    name: rail_0
    extents: [4.6, 0.06, 0.02]
    transform: {translate: [0, 0.25, -0.52]}
    material: {albedo: [0.6, 0.45, 0.3]}
  - primitive: box
    name: rail_1
    extents: [4.6, 0.06, 0.02]
    transform: {translate: [0, 0.75, -0.52]}
    material: {albedo: [0.6, 0.45, 0.3]}
  - {primitive: box, name: picket_0, extents: [0.08, 1.0, 0.02], transform: {translate: [-2.25, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_1, extents: [0.08, 1.0, 0.02], transform: {translate: [-2.10, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_2, extents: [0.08, 1.0, 0.02], transform: {translate: [-1.95, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_3, extents: [0.08, 1.0, 0.02], transform: {translate: [-1.80, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_4, extents: [0.08, 1.0, 0.02], transform: {translate: [-1.65, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_5, extents: [0.08, 1.0, 0.02], transform: {translate: [-1.50, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_6, extents: [0.08, 1.0, 0.02], transform: {translate: [-1.35, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_7, extents: [0.08, 1.0, 0.02], transform: {translate: [-1.20, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_8, extents: [0.08, 1.0, 0.02], transform: {translate: [-1.05, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_9, extents: [0.08, 1.0, 0.02], transform: {translate: [-0.90, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_10, extents: [0.08, 1.0, 0.02], transform: {translate: [-0.75, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_11, extents: [0.08, 1.0, 0.02], transform: {translate: [-0.60, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_12, extents: [0.08, 1.0, 0.02], transform: {translate: [-0.45, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_13, extents: [0.08, 1.0, 0.02], transform: {translate: [-0.30, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_14, extents: [0.08, 1.0, 0.02], transform: {translate: [-0.15, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_15, extents: [0.08, 1.0, 0.02], transform: {translate: [-0.00, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_16, extents: [0.08, 1.0, 0.02], transform: {translate: [0.15, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_17, extents: [0.08, 1.0, 0.02], transform: {translate: [0.30, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_18, extents: [0.08, 1.0, 0.02], transform: {translate: [0.45, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_19, extents: [0.08, 1.0, 0.02], transform: {translate: [0.60, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_20, extents: [0.08, 1.0, 0.02], transform: {translate: [0.75, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_21, extents: [0.08, 1.0, 0.02], transform: {translate: [0.90, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_22, extents: [0.08, 1.0, 0.02], transform: {translate: [1.05, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_23, extents: [0.08, 1.0, 0.02], transform: {translate: [1.20, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_24, extents: [0.08, 1.0, 0.02], transform: {translate: [1.35, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_25, extents: [0.08, 1.0, 0.02], transform: {translate: [1.50, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_26, extents: [0.08, 1.0, 0.02], transform: {translate: [1.65, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_27, extents: [0.08, 1.0, 0.02], transform: {translate: [1.80, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_28, extents: [0.08, 1.0, 0.02], transform: {translate: [1.95, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_29, extents: [0.08, 1.0, 0.02], transform: {translate: [2.10, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {primitive: box, name: picket_30, extents: [0.08, 1.0, 0.02], transform: {translate: [2.25, 0.5, -0.5]}, material: {albedo: [0.85, 0.82, 0.75]}}
  - {mesh: thin_grass.obj, name: grass, normals: face, material: {albedo: [0.35, 0.6, 0.25]}}
lights:
  - {type: directional, direction: [-0.4, -1.0, -0.5], color: [1.0, 0.96, 0.9], intensity: 0.6}
  - {type: point, position: [2.0, 3.0, 3.0], color: [0.9, 0.95, 1.0], intensity: 0.2}
effects: {ao: true, shading: true}
