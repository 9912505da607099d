python benchmarks/sphere_putbacks.py --device cpu --spacing 0.1 --box 2.4 2.4 2.4 --height 2.1 --radius 0.6 --settle 1.5 --floor 0 '{"warm_start": "off"}'
