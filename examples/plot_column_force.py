"""The force on the column of dam_break_column.yaml over time, from a run's series.csv (needs matplotlib)."""

import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def main(series: str, out: str) -> None:
    rows = list(csv.DictReader(open(series)))
    t = [float(r["time"]) for r in rows]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for axis in "xyz":
        ax.plot(t, [float(r[f"force_column_{axis}"]) for r in rows], label=f"F_{axis}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("force on the column [N]")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=120)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else "column_force.png")
