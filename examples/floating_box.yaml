# A box of 500 kg/m³ dropped into a tank from 2 cm above its floating height: it heaves, and settles at half its
# height under water. `python examples/plot_floating_box.py runs/box/series.csv` draws its curves.
scene:
  kind: custom
  spacing: 0.02
  settle_time: 0.3          # the fluid settles first; the box is held still until then
  container: {type: box, lo: [0, 0, 0], hi: [0.6, 0.35, 0.3]}
  fluids:
    - {name: water, shape: {type: box, lo: [0, 0, 0], hi: [0.6, 0.2, 0.3]}}
  solids:
    - name: box
      shape: {type: box, lo: [0.2, 0.17, 0.075], hi: [0.4, 0.27, 0.225]}
      body: {density: 500}
params: {dt: 0.002}
time: 2.5
