"""The floating box of floating_box.yaml over time, from a run's series.csv (needs matplotlib): its draft (the depth
of its bottom below the free surface) and the fluid's vertical force on it against its weight."""

import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

HEIGHT, DENSITY, BOX_AREA = 0.1, 500.0, 0.2 * 0.15  # the box's height [m], density [kg/m³], footprint [m²]
TANK_AREA, SPACING = 0.6 * 0.3, 0.02  # the tank's floor [m²], the particle spacing [m]


def draft(bottom: float, particles: int) -> float:
    # the free surface s holds the fluid's volume V = N d³ beside the box's submerged part: s·A = V + A_b (s − bottom)
    surface = (particles * SPACING**3 - BOX_AREA * bottom) / (TANK_AREA - BOX_AREA)
    return surface - bottom


def main(series: str, out: str) -> None:
    rows = [r for r in csv.DictReader(open(series)) if r["settling"] == "0"]
    t = [float(r["time"]) for r in rows]
    depth = [draft(float(r["body_box_y"]) - HEIGHT / 2, int(r["fluid"])) / HEIGHT for r in rows]
    weight = DENSITY * BOX_AREA * HEIGHT * 9.81
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.4))
    a.plot(t, depth, label="draft / height (surface from the volume N d³)")
    a.axhline(DENSITY / 1000.0, color="k", lw=0.8, ls="--", label="ρ_b / ρ0")
    a.set_xlabel("time [s]")
    a.set_ylabel("draft / box height")
    a.legend(fontsize=8)
    b.plot(t, [float(r["force_box_y"]) / weight for r in rows], lw=0.8, label="F_y of the fluid / weight")
    b.axhline(1.0, color="k", lw=0.8, ls="--")
    b.set_xlabel("time [s]")
    b.set_ylabel("F_y / m g")
    b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=120)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else "floating_box.png")
