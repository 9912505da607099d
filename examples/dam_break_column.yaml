# A dam break against a square column: the layout of Yeh & Petroff's experiment (as simulated by Gómez-Gesteira
# & Dalrymple 2004 and Raad & Bidoae 2005). A 1.6 m tank; 0.4 m of water, 0.3 m deep, across its whole width at
# one end; a 12 cm square column standing 0.9 m from that end, centred in the width. The force on the column
# over time is in the series (force_column_x, ...), the dashboard's job plots and summary.json.
#
#   dfsph run examples/dam_break_column.yaml --out runs/column
#   python examples/plot_column_force.py runs/column/series.csv column_force.png
scene:
  kind: custom
  spacing: 0.02                  # 9 000 fluid particles: a CPU can run it; 0.01 (72 000) for a GPU
  container: {type: box, lo: [0, 0, 0], hi: [1.6, 0.75, 0.61]}
  fluids:
    - name: water
      shape: {type: box, lo: [0, 0, 0], hi: [0.4, 0.3, 0.61]}
  solids:
    - name: column
      shape: {type: box, lo: [0.9, 0, 0.245], hi: [1.02, 0.75, 0.365]}
      measure: true
  track_front: true
params:
  dt: 0.001
time: 1.5
