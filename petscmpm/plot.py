"""Picture of an output file: particles coloured by a field at one output step.

    python -m petscmpm.plot out/vib.h5 --field stress --component 0 --out docs/img/vib.png
    python -m petscmpm.plot out/slope.h5 --field displacement --out out/slope.png

In 1D the field is drawn against the position; in 2D as a scatter plot of the particles.
``--field displacement`` draws |x - X0| (the run must have written X0).
"""

from __future__ import annotations

import argparse

import h5py
import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser(description="plot particles of a petscmpm HDF5 file")
    ap.add_argument("h5")
    ap.add_argument("--field", default="v")
    ap.add_argument("--component", type=int, default=0)
    ap.add_argument("--step", default="last", help="output step key, or 'last'")
    ap.add_argument("--title", default="")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with h5py.File(a.h5, "r") as f:
        dim = int(f.attrs["dim"])
        keys = sorted(f["particles"])
        g = f["particles"][keys[-1] if a.step == "last" else f"{int(a.step):08d}"]
        x = g["points"][:]
        if a.field == "displacement":
            if "X0" not in g:
                raise SystemExit("petscmpm.plot: error: --field displacement needs X0 in the "
                                 "output (-mpm_output_fields ...,X0)")
            val = np.hypot(*(x[:, :2] - g["X0"][:, :2]).T) if dim == 2 else \
                np.abs(x[:, 0] - g["X0"][:, 0])
        elif a.field not in g:
            raise SystemExit(f"petscmpm.plot: error: no field {a.field!r} in {a.h5}; fields: "
                             + ",".join(sorted(k for k in g if k != "points")))
        else:
            val = g[a.field][:]
        t = g.attrs["time"]
    val = val if val.ndim == 1 else val[:, a.component]
    fig, ax = plt.subplots(figsize=(6.4, 4.8 if dim == 2 else 3.6))
    if dim == 1:
        order = np.argsort(x[:, 0])
        ax.plot(x[order, 0], val[order], ".-", ms=3)
        ax.set_xlabel("x [m]")
        ax.set_ylabel(f"{a.field}[{a.component}]")
    else:
        sc = ax.scatter(x[:, 0], x[:, 1], c=val, s=max(1.0, 2e4 / len(x)), cmap="viridis")
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        label = "displacement [m]" if a.field == "displacement" else \
            f"{a.field}[{a.component}]"
        fig.colorbar(sc, ax=ax, label=label)
    ax.set_title(a.title or f"{a.field} at t = {t:.4g} s")
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)
    print(f"petscmpm.plot: wrote {a.out} ({a.field} at t = {t:.4g} s, from {a.h5})")


if __name__ == "__main__":
    main()
