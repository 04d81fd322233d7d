"""Material-point driver: one material point, no grid, along an element-test path.

    python -m petscmpm.element -options_file FILE -element_path triaxial -element_out out/tx

Any registered material (-mpm_material and its options) is driven in plane strain through
small strain increments with the same trial / tangent / commit interface the implicit
stepper uses, so what is calibrated here is what runs in MPM:

* ``triaxial``: plane-strain (biaxial) compression; eps_yy decreases by -element_strain
  in -element_steps steps, sigma_xx stays at the confining pressure (Newton on eps_xx with
  the consistent tangent), eps_zz = 0; the point starts at the isotropic stress
  -element_confining (compression positive).
* ``oedometer``: eps_yy decreases, eps_xx = eps_zz = 0, from an unstressed start.
* ``simple_shear``: gamma_xy = 2 eps_xy grows to -element_strain, eps_xx = eps_yy = 0, from
  the confining stress.
* ``isotropic``: in-plane extension eps_xx = eps_yy growing to -element_strain (> 0 pulls)
  from the confining stress.
* ``strain_path:CSV``: rows exx,eyy,exy of total strain (a header line is skipped).

Writes STEM.csv (strain, stress, p, q, plastic shear strain per step) and STEM.png (stress
path in p-q and q against the controlled strain) with -element_out STEM.
"""

from __future__ import annotations

import contextlib
import os
import sys

import numpy as np

from petscmpm.errors import UserError
from petscmpm.options import Option

PATHS = ("triaxial", "oedometer", "simple_shear", "isotropic")
OPTIONS = (
    Option("element_path", "string", "triaxial", "element test: triaxial|oedometer|"
           "simple_shear|isotropic|strain_path:CSV"),
    Option("element_strain", "real", 0.05, "final controlled strain (axial compression, "
           "shear gamma, or in-plane extension)", minimum=0.0, strict_min=True),
    Option("element_steps", "int", 200, "strain increments", minimum=1),
    Option("element_confining", "real", 100e3, "confining pressure sigma_3 [Pa], "
           "compression positive (triaxial, simple_shear, isotropic)", minimum=0.0),
    Option("element_out", "string", "", "output stem: STEM.csv and STEM.png"),
)


class PointState:
    """One material point with the fields a material asks for, and the ``access``
    interface of the particles."""

    def __init__(self, fields, comm):
        self.fields = {}
        self.data = {}
        for name, bs, dtype in fields:
            self.fields[name] = (bs, dtype)
            self.data[name] = np.zeros((1, bs), dtype=dtype)
        self.comm = comm
        self.dim = 2
        self.local_size = 1

    def has(self, name):
        return name in self.fields

    @contextlib.contextmanager
    def access(self, *names):
        views = [self.data[n] for n in names]
        yield views if len(views) > 1 else views[0]


def _increments(path, strain, steps, csv_path=None):
    """Controlled strain increments (steps, 3) of (exx, eyy, exy) and whether eps_xx is
    free (stress-controlled)."""
    d = strain / steps
    if path == "triaxial":
        return np.tile([0.0, -d, 0.0], (steps, 1)), True
    if path == "oedometer":
        return np.tile([0.0, -d, 0.0], (steps, 1)), False
    if path == "simple_shear":
        return np.tile([0.0, 0.0, 0.5 * d], (steps, 1)), False
    if path == "isotropic":
        return np.tile([d, d, 0.0], (steps, 1)), False
    rows = []
    with open(csv_path) as fh:
        for line in fh:
            try:
                rows.append([float(v) for v in line.split(",")[:3]])
            except ValueError:
                continue
    if len(rows) < 2:
        raise UserError(f"option -element_path: value 'strain_path:{csv_path}' is not allowed;"
                        " give at least two rows exx,eyy,exy")
    return np.diff(np.array(rows), axis=0), False


def run_element(reader, comm=None):
    """Drive the material of the options database along the path; returns the history
    (steps + 1, 11): exx, eyy, exy, sxx, syy, szz, sxy, p, q, xi, kind-free flag."""
    from petsc4py import PETSc

    from petscmpm.registry import Registry
    from petscmpm.simulation import core_options

    registry = Registry()
    reader.add_prefix("element_")
    reader.declare(*OPTIONS, *core_options(registry))
    get = reader.get
    path = get("element_path")
    csv_path = None
    if path.startswith("strain_path:"):
        csv_path = path.split(":", 1)[1]
        if not os.path.isfile(csv_path):
            raise UserError(f"option -element_path: value {path!r} is not allowed; no such "
                            "file")
    elif path not in PATHS:
        raise UserError(f"option -element_path: value {path!r} is not allowed; allowed: "
                        + "|".join(PATHS) + "|strain_path:CSV")
    name = get("mpm_material") or "linear_elastic"
    material = registry.get("materials", name, "mpm_material")(reader, 2, None)
    if not hasattr(material, "trial"):
        raise UserError(f"option -mpm_material: value {name!r} is not allowed; the element "
                        "driver needs the implicit interface (trial / tangent)")
    material.prestress = True
    steps, strain = get("element_steps"), get("element_strain")
    s3 = get("element_confining") if path in ("triaxial", "simple_shear", "isotropic") else 0.0
    out_stem = get("element_out")
    comm = comm or PETSc.COMM_SELF
    fields = [("x", 2, float), ("v", 2, float), ("mass", 1, float), ("vol0", 1, float),
              ("F", 4, float), ("stress", 4, float), ("id", 1, np.int64), ("X0", 2, float)]
    fields += [f for f in material.fields() if f[0] not in {g[0] for g in fields}]
    pt = PointState(fields, comm)
    with pt.access("F", "vol0") as (F, v0):
        F[0] = (1.0, 0.0, 0.0, 1.0)
        v0[0] = 1.0
    material.initialize(pt)
    if s3 > 0:
        material.set_initial_stress(pt, np.array([[-s3, 0.0, 0.0, -s3]]), np.array([-s3]))
    reader.check_left()
    incs, free_x = _increments(path, strain, steps, csv_path)
    hist = [_row(pt, np.zeros(3))]
    eps = np.zeros(3)
    state = {}
    for k in range(incs.shape[0]):
        de = incs[k].copy()
        for _it in range(30):  # Newton on eps_xx for a stress-controlled sigma_xx
            H = np.array([[de[0], de[2], de[2], de[1]]])
            n = 1
            if state.get("n") != n:
                state.update(n=n, F=np.zeros((1, 4)), stress=np.zeros((1, 4)))
            material.trial(pt, H, state)
            if not free_x:
                break
            r = state["stress"][0, 0] + s3
            T = np.zeros((1, 16))
            material.tangent(pt, H, state, T)
            if abs(r) <= 1e-12 * max(s3, abs(state["stress"][0, 3]), 1.0):
                break
            de[0] -= r / T[0, 0]
        else:
            raise UserError(f"element test: the stress-controlled sigma_xx did not converge at "
                            f"step {k + 1} (Newton residual {r:.3g} Pa)")
        material.commit(pt, state)
        eps += de
        hist.append(_row(pt, eps))
    hist = np.array(hist)
    if out_stem:
        _write(out_stem, hist, path, material.name)
    return hist


def _row(pt, eps):
    with pt.access("stress") as s:
        sxx, sxy, syy = s[0, 0], s[0, 1], s[0, 3]
    szz = pt.data["stress_zz"][0, 0] if pt.has("stress_zz") else 0.0
    xi = pt.data["plastic_shear_strain"][0, 0] if pt.has("plastic_shear_strain") else 0.0
    p = -(sxx + syy + szz) / 3.0  # mean stress, compression positive
    dev = np.array([sxx + p, syy + p, szz + p])
    q = np.sqrt(1.5 * (dev @ dev + 2.0 * sxy * sxy))  # von Mises equivalent
    return [eps[0], eps[1], eps[2], sxx, syy, szz, sxy, p, q, xi]


COLUMNS = ("exx", "eyy", "exy", "sxx", "syy", "szz", "sxy", "p", "q", "plastic_shear_strain")


def _write(stem, hist, path, material):
    d = os.path.dirname(os.path.abspath(stem))
    os.makedirs(d, exist_ok=True)
    with open(stem + ".csv", "w") as fh:
        fh.write(",".join(COLUMNS) + "\n")
        for r in hist:
            fh.write(",".join(repr(float(v)) for v in r) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6), layout="constrained")
    ax[0].plot(hist[:, 7] / 1e3, hist[:, 8] / 1e3, "C0-")
    ax[0].set_xlabel("p [kPa] (compression positive)")
    ax[0].set_ylabel("q [kPa]")
    ax[0].set_title(f"{material}, {path}: stress path", fontsize=9)
    strain = {"simple_shear": 2 * hist[:, 2]}.get(path.split(":")[0], None)
    label = "gamma_xy [-]" if strain is not None else "-eps_yy [-]"
    if path == "isotropic":
        strain, label = hist[:, 0], "eps_xx = eps_yy [-]"
    if strain is None:
        strain = -hist[:, 1]
    ax[1].plot(strain, hist[:, 8] / 1e3, "C1-")
    ax[1].set_xlabel(label)
    ax[1].set_ylabel("q [kPa]")
    ax[1].set_title("stress-strain", fontsize=9)
    for a in ax:
        a.grid(True, alpha=0.3)
    fig.savefig(stem + ".png", dpi=100)
    plt.close(fig)


def main(argv=None) -> int:
    argv = list(sys.argv if argv is None else argv)
    import petsc4py

    petsc4py.init(argv)
    from petsc4py import PETSc

    from petscmpm.options import OptionReader

    reader = OptionReader(PETSc.Options())
    try:
        hist = run_element(reader)
    except UserError as err:
        PETSc.Sys.Print(f"petscmpm.element: error: {err}")
        for name in PETSc.Options().getAll():
            PETSc.Options().hasName(name)
        return 1
    last = hist[-1]
    PETSc.Sys.Print(f"petscmpm.element: {hist.shape[0] - 1} steps; final sxx {last[3]:.6g}, "
                    f"syy {last[4]:.6g}, szz {last[5]:.6g}, sxy {last[6]:.6g} Pa; p "
                    f"{last[7]:.6g}, q {last[8]:.6g} Pa")
    return 0


if __name__ == "__main__":
    sys.exit(main())
