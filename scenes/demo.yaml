# clao's demo: a room corner with objects resting on the floor, so that AO shows in the
# contact shadows under the spheres, the creases where walls meet the floor and each other,
# and between the stacked boxes. Primitives only: needs no file outside the package.
name: demo
description: room corner with spheres, stacked boxes and a column
camera: {position: [3.4, 2.4, 4.2], look_at: [-0.9, 0.8, -1.3], up: [0, 1, 0], fov_y: 55,
         near: 0.05, far: 100}
image: {width: 640, height: 360}
objects:
  - {primitive: plane, name: floor, size: [14, 14], material: {albedo: [0.75, 0.75, 0.72]}}
  - primitive: plane
    name: back_wall
    size: [14, 8]
    transform: {rotate: [90, 0, 0], translate: [0, 4, -3]}
    material: {albedo: [0.80, 0.76, 0.68]}
  - primitive: plane
    name: left_wall
    size: [8, 14]
    transform: {rotate: [0, 0, -90], translate: [-3, 4, 0]}
    material: {albedo: [0.70, 0.74, 0.80]}
  - primitive: sphere
    name: big_sphere
    radius: 0.9
    subdivisions: 4
    transform: {translate: [-1.8, 0.9, -1.8]}
    material: {albedo: [0.85, 0.30, 0.25]}
  - primitive: sphere
    name: small_sphere
    radius: 0.45
    subdivisions: 3
    transform: {translate: [1.6, 0.45, 0.9]}
    material: {albedo: [0.90, 0.80, 0.30]}
  - primitive: box
    name: lower_box
    extents: [1.4, 1.0, 1.4]
    transform: {rotate: [0, 25, 0], translate: [0.6, 0.5, -1.6]}
    material: {albedo: [0.30, 0.45, 0.80]}
  - primitive: box
    name: upper_box
    extents: [0.8, 0.8, 0.8]
    transform: {rotate: [0, -10, 0], translate: [0.5, 1.4, -1.7]}
    material: {albedo: [0.35, 0.70, 0.45]}
  - primitive: cylinder
    name: column
    radius: 0.3
    height: 2.6
    transform: {translate: [-0.4, 1.3, 0.4]}
    material: {albedo: [0.85, 0.85, 0.85]}
lights:
  - {type: directional, direction: [-0.5, -1.0, -0.6], color: [1.0, 0.96, 0.9], intensity: 0.55}
  - {type: point, position: [3.0, 4.5, 3.0], color: [0.9, 0.95, 1.0], intensity: 0.2}
effects: {ao: true, shading: true}
