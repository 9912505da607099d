# SPlisHSPlasH's DamBreakWithObjects in the lab's terms (its tank moved to the origin and cut to 3 m high; its
# rotated cylinder standing upright, its torus left out): a water column breaks under a light sphere and a cylinder
# that drop into it and are carried along. The bodies are lighter than water (200 and 700 kg/m³).
scene:
  kind: custom
  spacing: 0.05
  container: {type: box, lo: [0, 0, 0], hi: [3.1, 3.0, 1.6]}
  fluids:
    - {name: water, shape: {type: box, lo: [0.05, 0, 0.05], hi: [1.55, 1.5, 1.55]}}
  solids:
    - name: sphere
      shape: {type: sphere, center: [1.65, 2.0, 0.8], radius: 0.2}
      body: {density: 200, restitution: 0.6}
    - name: cylinder
      shape: {type: cylinder, center: [1.35, 2.4, 0.8], radius: 0.1, height: 0.5, axis: y}
      body: {density: 700, restitution: 0.6}
params: {dt: 0.002}
time: 3.0
