# Caustics test scene: the Cornell box of ../cornell-box/scene.yaml (same camera, walls, light)
# with its two boxes replaced by a glass sphere (IOR 1.5) and a mirror sphere.
# The glass sphere hangs 0.3 above the floor: a ball lens of radius 0.25 (focal length
# n R / (2 (n - 1)) = 0.375 from its centre) then images the ceiling light onto the floor in
# front of it, in view of the camera, instead of into its own contact point.
camera:
  fov: 39.3077
  fov_axis: smaller
  width: 256
  height: 256
  to_world:
    - [-1.0, 0.0, 0.0, 0.0]
    - [0.0, 0.9999999403953552, 0.0, 0.0]
    - [0.0, 0.0, -0.9999999403953552, 3.9000000953674316]
    - [0.0, 0.0, 0.0, 1.0]
materials:
  white: {type: diffuse, reflectance: [0.885809, 0.698859, 0.666422]}
  green: {type: diffuse, reflectance: [0.105421, 0.37798, 0.076425]}
  red: {type: diffuse, reflectance: [0.570068, 0.0430135, 0.0443706]}
  glass: {type: dielectric, ior: 1.5}
  mirror: {type: mirror, reflectance: [0.95, 0.95, 0.95]}
shapes:
  - name: light
    type: rectangle
    material: white
    emitter: {type: area, radiance: [18.387, 13.9873, 6.75357]}
    to_world:
      - [0.22999998927116394, 0.0, 0.0, 0.0]
      - [0.0, -8.305163667898796e-09, -0.1899999976158142, 0.9900000095367432]
      - [0.0, 0.1899999976158142, -8.305163667898796e-09, 0.009999999776482582]
      - [0.0, 0.0, 0.0, 1.0]
  - name: floor
    type: rectangle
    material: white
    to_world:
      - [0.9999999403953552, 0.0, 0.0, 0.0]
      - [0.0, -4.371138828673793e-08, 1.0, -1.0]
      - [0.0, -1.0, -4.371138828673793e-08, 0.0]
      - [0.0, 0.0, 0.0, 1.0]
  - name: ceiling
    type: rectangle
    material: white
    to_world:
      - [0.9999999403953552, 0.0, 0.0, 0.0]
      - [0.0, -4.371138828673793e-08, -1.0, 1.0]
      - [0.0, 1.0, -4.371138828673793e-08, 0.0]
      - [0.0, 0.0, 0.0, 1.0]
  - name: back
    type: rectangle
    material: white
    to_world:
      - [1.0, 0.0, 0.0, 0.0]
      - [0.0, 1.0, 0.0, 0.0]
      - [0.0, 0.0, 1.0, -1.0]
      - [0.0, 0.0, 0.0, 1.0]
  - name: green-wall
    type: rectangle
    material: green
    to_world:
      - [-4.371138828673793e-08, 0.0, -1.0, 1.0]
      - [0.0, 0.9999999403953552, 0.0, 0.0]
      - [1.0, 0.0, -4.371138828673793e-08, 0.0]
      - [0.0, 0.0, 0.0, 1.0]
  - name: red-wall
    type: rectangle
    material: red
    to_world:
      - [-4.371138828673793e-08, 0.0, 1.0, -1.0]
      - [0.0, 0.9999999403953552, 0.0, 0.0]
      - [-1.0, 0.0, -4.371138828673793e-08, 0.0]
      - [0.0, 0.0, 0.0, 1.0]
  - name: glass-sphere
    type: sphere
    material: glass
    center: [0.35, -0.45, 0.35]
    radius: 0.25
  - name: mirror-sphere
    type: sphere
    material: mirror
    center: [-0.4, -0.67, -0.3]
    radius: 0.33
