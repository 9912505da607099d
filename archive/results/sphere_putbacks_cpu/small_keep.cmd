python benchmarks/sphere_putbacks.py --device cpu --spacing 0.1 --box 1.6 1.6 1.6 --height 1.4 --radius 0.4 --settle 1.5 '{"warm_start": "off"}'
