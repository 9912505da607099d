python benchmarks/sphere_putbacks.py --device cpu --spacing 0.1 --box 2.4 2.4 2.4 --height 2.1 --radius 0.6 --settle 1.5 --scene {"keep_fluid_out": false} '{"warm_start": "off"}'
