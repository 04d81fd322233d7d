"""Undrained clay: elasto-plastic Tresca with strain-rate, softening and water-content effects.

Seed §3.1 (eq. 63-70; Einav & Randolph 2005, Boukpeti et al. 2012), plane strain.  Stress is
integrated in rate form with the Jaumann rate,

    sigma' = lambda tr(D) I + 2 G D,   d sigma/dt = sigma' + W sigma - sigma W,

and returned onto the Tresca surface of the plane, tau = sqrt(((s_xx - s_yy)/2)^2 + s_xy^2)
<= s_u, by scaling the in-plane deviator (no plastic volume change: the non-associated,
non-dilatant flow of the seed).  The undrained shear strength is

    s_u = s_u,ref(w) (gamma_dot / gamma_dot_ref)^beta [1/S_t + (1 - 1/S_t) exp(-3 xi / xi_95)]
                                                                       (eq. 64, 67, 70)

with the power law of the strain rate taken at no less than the reference rate, the shear
strain rate gamma_dot = sqrt(2 e:e) of the deviatoric rate e (eq. 66; 3D deviator, D_zz =
0), the accumulated plastic (engineering) shear strain xi, the sensitivity S_t and
s_u,ref = a (w/100)^-b from the water content w in % (eq. 69; a is s_u at w = 100 %)
when -mpm_tresca_water_content is set, else -mpm_tresca_su.  With
-mpm_tresca_rate_modulus the shear modulus follows the same power law (eq. 65), which
keeps the elastic shear strain at yield independent of the rate.
The return solves tau_trial - G dxi = s_u(xi + dxi) for the plastic increment (safeguarded
Newton), so that on monotonic loading gamma = tau/G + xi holds exactly with tau = s_u(xi).
The implicit stepper gets the small-strain form of the same return (no spin, no rate
effect: it refuses -mpm_tresca_beta > 0) with its consistent tangent.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from petscmpm.errors import UserError
from petscmpm.materials.base import row
from petscmpm.materials.mohr_coulomb import (
    jaumann_trial_3d,
    mc_return,
    principal_return_3d,
    principal_trial_3d,
    return_tangent,
    small_strain_trial,
)
from petscmpm.materials.plane_plastic import PlanePlastic
from petscmpm.options import Option
from petscmpm.particles import REAL
from petscmpm.transfer import update_f_row

OPTIONS = (
    Option("mpm_tresca_su", "real", 1.0e4, "Tresca: reference undrained shear strength "
           "s_u,ref [Pa] (unless -mpm_tresca_water_content is set)", minimum=0.0,
           strict_min=True),
    Option("mpm_tresca_water_content", "real", 0.0, "Tresca: water content w [%]; > 0 gives "
           "s_u,ref = a (w/100)^-b (seed eq. 69)", minimum=0.0),
    Option("mpm_tresca_a", "real", 1.0e3, "Tresca: s_u,ref at w = 100 % [Pa] (eq. 69)",
           minimum=0.0, strict_min=True),
    Option("mpm_tresca_b", "real", 1.0, "Tresca: water-content exponent b (eq. 69)",
           minimum=0.0),
    Option("mpm_tresca_beta", "real", 0.0, "Tresca: strain-rate exponent beta of the power "
           "law (seed eq. 64; 0 = no rate effect)", minimum=0.0, maximum=1.0),
    Option("mpm_tresca_rate_ref", "real", 1.0, "Tresca: reference shear strain rate "
           "gamma_dot_ref [1/s]", minimum=0.0, strict_min=True),
    Option("mpm_tresca_rate_modulus", "bool", False, "Tresca: scale the shear modulus with "
           "the same power law (eq. 65)"),
    Option("mpm_tresca_sensitivity", "real", 1.0, "Tresca: sensitivity S_t = s_u,peak / "
           "s_u,remoulded (eq. 67-68; 1 = no softening)", minimum=1.0),
    Option("mpm_tresca_xi95", "real", 1.0, "Tresca: accumulated plastic shear strain for "
           "95 % of the strength loss (eq. 67)", minimum=0.0, strict_min=True),
    Option("mpm_tresca_tension", "real", float("inf"), "Tresca: tension cut-off T [Pa] on "
           "the mean total stress (s_xx + s_yy + s_zz)/3 <= T, by an isotropic shift after "
           "the return (inf = none; 0 = no tension)"),
    Option("mpm_tresca_tension_gap", "bool", False, "Tresca: the tension cut-off opens a "
           "gap: the volumetric strain it removes is recovered first on compression, at no "
           "mean-stress change, and an opened particle's P-wave speed counts only its "
           "elastic dilation in the time step (-mpm_cfl_density current)"),
    Option("mpm_tresca_surface", "choice", "plane", "Tresca: the yield surface of plane "
           "strain: 'plane' = the seed's in-plane tau <= s_u (sigma_zz elastic), "
           "'principal' = (sigma_1 - sigma_3)/2 <= s_u over the three principal stresses "
           "with sigma_zz (axisymmetric runs always use it)", choices=("plane", "principal")),
    Option("mpm_tresca_band_thickness", "real", 0.0, "Tresca: shear-band thickness t [m] "
           "of the softening regularisation: on a grid with h > t, xi_95 is scaled by t/h so "
           "that the strength is lost over the same slip xi_95 t across one band of cells "
           "(seed §3.4.2; 0 = no scaling)", minimum=0.0),
)


@nb.njit(cache=True, inline="always")
def _softening(xi, inv_st, xi95):
    """[1/S_t + (1 - 1/S_t) exp(-3 xi / xi_95)] and its derivative in xi (eq. 67)."""
    e = (1.0 - inv_st) * math.exp(-3.0 * xi / xi95)
    return inv_st + e, -3.0 / xi95 * e


@nb.njit(cache=True, inline="always")
def _plastic_increment(tau_tr, G, su_rate, xi, inv_st, xi95):
    """dxi in [0, tau_tr/G] with tau_tr - G dxi = su_rate S(xi + dxi): Newton safeguarded
    by bisection (g(0) > 0 > g(tau_tr/G))."""
    lo, hi = 0.0, tau_tr / G
    d = (tau_tr - su_rate * _softening(xi, inv_st, xi95)[0]) / G  # perfectly plastic guess
    for _ in range(60):
        s, ds = _softening(xi + d, inv_st, xi95)
        g = tau_tr - G * d - su_rate * s
        if abs(g) <= 1e-14 * tau_tr:
            break
        if g > 0.0:
            lo = d
        else:
            hi = d
        dg = -G - su_rate * ds
        step = d - g / dg if dg < 0.0 else 0.5 * (lo + hi)
        d = step if lo < step < hi else 0.5 * (lo + hi)
    return d


@nb.njit(cache=True, inline="always")
def _tresca_return(a, b, c, G, su_rate, xi, inv_st, xi95):
    """In-plane Tresca return of the trial stress (a, b, c) = (s_xx, s_yy, s_xy): the
    deviator scaled by f = (tau_tr - G dxi)/tau_tr when tau_tr exceeds s_u(xi).  Returns
    (s_xx, s_yy, s_xy, dxi, f, tau_tr, sd_tr, c_tr)."""
    mean, sd = 0.5 * (a + b), 0.5 * (a - b)
    tau = math.sqrt(sd * sd + c * c)
    dxi, f = 0.0, 1.0
    if tau > su_rate * _softening(xi, inv_st, xi95)[0]:
        dxi = _plastic_increment(tau, G, su_rate, xi, inv_st, xi95)
        f = (tau - G * dxi) / tau
    return mean + f * sd, mean - f * sd, f * c, dxi, f, tau, sd, c


@nb.njit(cache=True, inline="always")
def _parameters(lame, prm, p):
    """(lambda, mu, s_u,ref, beta, gamma_dot_ref, 1/S_t, xi_95) of particle p."""
    q = row(lame, p)
    r = row(prm, p)
    return (lame[q, 0], lame[q, 1], prm[r, 0], prm[r, 1], prm[r, 2], prm[r, 3], prm[r, 4])


@nb.njit(cache=True, inline="always")
def _cut_tension(stress, szz, p, tension):
    """Tension cut-off on the mean total stress: m = (s_xx + s_yy + s_zz)/3 <= T, by an
    isotropic shift (the deviator, hence the Tresca state, unchanged); T = inf: none.
    Returns the shift d >= 0."""
    m = (stress[p, 0] + stress[p, 3] + szz[p, 0]) / 3.0
    if m > tension:
        d = m - tension
        stress[p, 0] -= d
        stress[p, 3] -= d
        szz[p, 0] -= d
        return d
    return 0.0


@nb.njit(cache=True, inline="always")
def _closing_rate(gap, tr, dt):
    """The volumetric rate c >= 0 that closes the tension gap on compression (tr D < 0):
    all of -tr D until the gap is closed; the elastic rate is then D + (c/3) I."""
    if gap > 0.0 and tr < 0.0:
        return min(gap, -tr * dt) / dt
    return 0.0


@nb.njit(cache=True)
def _gap_dilation(F, gap, ratio):
    """max_p J_p max(exp(-g_p), mu/(lambda + 2 mu)): the dilation that sets the P-wave
    speed c_0 sqrt(J) of an opened particle, whose bulk stiffness acts only once its gap
    g = ln(J/J_el) has closed (its shear wave c_s = c_0 sqrt(mu/(lambda + 2 mu)) at once);
    ``ratio`` (n or 1) = mu/(lambda + 2 mu)."""
    jmax = 1.0
    for p in range(F.shape[0]):
        J = F[p, 0] * F[p, 3] - F[p, 1] * F[p, 2]
        r = ratio[row(ratio, p)]
        jmax = max(jmax, J * max(math.exp(-gap[p, 0]), r))
    return jmax


@nb.njit(cache=True)
def _update(L, dt, lame, prm, rate_modulus, F, stress, szz, xi, rate, tension, gap):
    """F, stress (n, 4), out-of-plane stress szz, xi and the shear strain rate, in place;
    ``lame`` rows [lambda, mu] and ``prm`` rows [s_u,ref, beta, gamma_dot_ref, 1/S_t,
    xi_95] (PARAMS): one, or one per particle; ``gap`` (n, 1) the tension gap, or (0, 1)
    without one."""
    Fn = np.empty(4)
    has_gap = gap.shape[0] == stress.shape[0]
    for p in range(stress.shape[0]):
        lam, mu, su_ref, beta, rate_ref, inv_st, xi95 = _parameters(lame, prm, p)
        update_f_row(L, dt, F, p, 2, Fn)
        d00, d11 = L[p, 0], L[p, 3]
        d01 = 0.5 * (L[p, 1] + L[p, 2])
        w = 0.5 * (L[p, 1] - L[p, 2])  # spin W = [[0, w], [-w, 0]]
        tr = d00 + d11
        m = tr / 3.0  # deviatoric rate with D_zz = 0 (eq. 66)
        e00, e11, ezz = d00 - m, d11 - m, -m
        gdot = math.sqrt(2.0 * (e00 * e00 + e11 * e11 + ezz * ezz + 2.0 * d01 * d01))
        rate[p, 0] = gdot
        r = (gdot / rate_ref) ** beta if gdot > rate_ref else 1.0  # power law (eq. 64-65)
        G = mu * r if rate_modulus else mu
        dzz = 0.0
        if has_gap:  # the gap closes first: elastic rate D + (c/3) I
            cl = _closing_rate(gap[p, 0], tr, dt)
            gap[p, 0] -= cl * dt
            d00, d11, dzz, tr = d00 + cl / 3.0, d11 + cl / 3.0, cl / 3.0, tr + cl
        a, c, b = stress[p, 0], stress[p, 1], stress[p, 3]
        # Jaumann: W sigma - sigma W = [[2 w c, w (b - a)], [w (b - a), -2 w c]]
        a += dt * (lam * tr + 2.0 * G * d00 + 2.0 * w * c)
        b += dt * (lam * tr + 2.0 * G * d11 - 2.0 * w * c)
        c += dt * (2.0 * G * d01 + w * (stress[p, 3] - stress[p, 0]))
        szz[p, 0] += dt * (lam * tr + 2.0 * G * dzz)
        sx, sy, sxy, dxi, _, _, _, _ = _tresca_return(a, b, c, G, su_ref * r, xi[p, 0],
                                                      inv_st, xi95)
        xi[p, 0] += dxi
        stress[p, 0] = sx
        stress[p, 3] = sy
        stress[p, 1] = sxy
        stress[p, 2] = sxy
        d = _cut_tension(stress, szz, p, tension)
        if has_gap:  # the removed mean stress as opened volume: d / K, K = lambda + 2G/3
            gap[p, 0] += d / (lam + 2.0 * G / 3.0)


@nb.njit(cache=True)
def _update_principal(L, dt, lame, prm, rate_modulus, F, stress, szz, xi, rate, tension,
                      gap):
    """``_update`` on the full Tresca surface (sigma_1 - sigma_3)/2 <= s_u over the three
    principal stresses, the out-of-plane stress szz taking part in the return: the
    Mohr-Coulomb principal return with phi = psi = 0 (planes, edges;
    petscmpm.materials.mohr_coulomb), with the softening at the step's start xi (first
    order in dt, as Mohr-Coulomb's).  Plane strain: D_zz = 0; axisymmetric (L has a
    fifth column): L[:, 4] is the hoop rate D_tt = v_r / r and szz = sigma_tt."""
    Fn = np.empty(4)
    out = np.empty(4)
    M = np.empty((4, 4))
    has_gap = gap.shape[0] == stress.shape[0]
    for p in range(stress.shape[0]):
        lam, mu, su_ref, beta, rate_ref, inv_st, xi95 = _parameters(lame, prm, p)
        update_f_row(L, dt, F, p, 2, Fn)
        d00, d11 = L[p, 0], L[p, 3]
        dzz = L[p, 4] if L.shape[1] > 4 else 0.0
        d01 = 0.5 * (L[p, 1] + L[p, 2])
        w = 0.5 * (L[p, 1] - L[p, 2])
        tr = d00 + d11 + dzz
        m = tr / 3.0  # eq. 66 (with the hoop rate if axisymmetric)
        e00, e11, ezz = d00 - m, d11 - m, dzz - m
        gdot = math.sqrt(2.0 * (e00 * e00 + e11 * e11 + ezz * ezz + 2.0 * d01 * d01))
        rate[p, 0] = gdot
        r = (gdot / rate_ref) ** beta if gdot > rate_ref else 1.0
        G = mu * r if rate_modulus else mu
        if has_gap:  # the gap closes first (``_update``)
            cl = _closing_rate(gap[p, 0], tr, dt)
            gap[p, 0] -= cl * dt
            d00, d11, dzz, tr = d00 + cl / 3.0, d11 + cl / 3.0, dzz + cl / 3.0, tr + cl
        a, c, b = stress[p, 0], stress[p, 1], stress[p, 3]
        na = a + dt * (lam * tr + 2.0 * G * d00 + 2.0 * w * c)
        nb_ = b + dt * (lam * tr + 2.0 * G * d11 - 2.0 * w * c)
        nc = c + dt * (2.0 * G * d01 + w * (b - a))
        nz = szz[p, 0] + dt * (lam * tr + 2.0 * G * dzz)
        su = su_ref * r * _softening(xi[p, 0], inv_st, xi95)[0]
        _, dxi = mc_return(na, nb_, nz, nc, lam, G, su, 0.0, 1.0, 0.0, np.inf, out, M, False)
        stress[p, 0], stress[p, 3], szz[p, 0] = out[0], out[1], out[2]
        stress[p, 1] = stress[p, 2] = out[3]
        xi[p, 0] += dxi
        d = _cut_tension(stress, szz, p, tension)
        if has_gap:
            gap[p, 0] += d / (lam + 2.0 * G / 3.0)


@nb.njit(cache=True)
def _update_principal_3d(L, dt, lame, prm, rate_modulus, F, stress, xi, rate, tension):
    """``_update_principal`` in 3D: the deviatoric rate of the full D (eq. 66), the strain-
    rate and softening factors of s_u, the Jaumann trial and the Mohr-Coulomb principal
    return with phi = psi = 0 (mohr_coulomb.principal_return_3d), then the cut-off on the
    mean stress."""
    Fn, trial = np.empty(9), np.empty(9)
    A, V, Ds = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    s, sout = np.empty(3), np.empty(3)
    for p in range(stress.shape[0]):
        lam, mu, su_ref, beta, rate_ref, inv_st, xi95 = _parameters(lame, prm, p)
        update_f_row(L, dt, F, p, 3, Fn)
        m = (L[p, 0] + L[p, 4] + L[p, 8]) / 3.0
        e2 = 0.0  # e : e of the deviatoric rate
        for a in range(3):
            for b in range(3):
                e = 0.5 * (L[p, 3 * a + b] + L[p, 3 * b + a]) - (m if a == b else 0.0)
                e2 += e * e
        gdot = math.sqrt(2.0 * e2)
        rate[p, 0] = gdot
        r = (gdot / rate_ref) ** beta if gdot > rate_ref else 1.0  # eq. 64-65
        G = mu * r if rate_modulus else mu
        jaumann_trial_3d(L, p, dt, lam, G, stress, 0.0, trial)
        su = su_ref * r * _softening(xi[p, 0], inv_st, xi95)[0]
        xi[p, 0] += principal_return_3d(trial, lam, G, su, 0.0, 1.0, 0.0, np.inf, stress, p,
                                        A, V, s, sout, Ds)
        mean = (stress[p, 0] + stress[p, 4] + stress[p, 8]) / 3.0
        if mean > tension:  # the cut-off on the mean stress (``_cut_tension``)
            for a in (0, 4, 8):
                stress[p, a] -= mean - tension


# per-particle parameter rows of the kernels (-body_NAME_profile_<name>)
PARAMS = ("tresca_su", "tresca_beta", "tresca_rate_ref", "tresca_sensitivity", "tresca_xi95")


class Tresca(PlanePlastic):
    name = "tresca"
    dims = (2, 3)  # plane strain, and 3D explicit on the principal surface
    axisymmetric_capable = True
    params_field = "tresca_params"
    profile_parameters = ("E", "nu", "density", "tresca_su", "tresca_water_content",
                          "tresca_a", "tresca_b", "tresca_beta", "tresca_rate_ref",
                          "tresca_sensitivity", "tresca_xi95")

    def __init__(self, reader, dim, given=None):
        super().__init__(reader, dim, given)
        self.check_dim(reader, dim)
        reader.declare(*OPTIONS)
        self._get = get = reader.get  # a profile may need an option read lazily here
        self.water_content = get("mpm_tresca_water_content")
        self.a = self.b = None
        if self.water_content > 0.0:  # eq. 69
            self.a, self.b = get("mpm_tresca_a"), get("mpm_tresca_b")
            self.su_ref = self.a * (self.water_content / 100.0) ** (-self.b)
        else:
            self.su_ref = get("mpm_tresca_su")
        self.beta = get("mpm_tresca_beta")
        self.rate_ref = get("mpm_tresca_rate_ref") if self.beta > 0.0 else 1.0
        self.rate_modulus = get("mpm_tresca_rate_modulus") if self.beta > 0.0 else False
        self.sensitivity = get("mpm_tresca_sensitivity")
        self.xi95 = get("mpm_tresca_xi95") if self.sensitivity > 1.0 else 1.0
        self.band = get("mpm_tresca_band_thickness") if self.sensitivity > 1.0 else 0.0
        self.tension = get("mpm_tresca_tension")
        # the gap needs a cut-off to open it (else the option is left unread: an error)
        self.gap = self.tension != float("inf") and get("mpm_tresca_tension_gap")
        if dim == 3 and self.gap:
            raise UserError("option -mpm_tresca_tension_gap: value true is not allowed with "
                            "-mpm_dim 3 (the gap's dilation is plane); leave it unset")
        if dim == 3 and reader.is_set("mpm_tresca_surface") \
                and get("mpm_tresca_surface") != "principal":
            raise UserError("option -mpm_tresca_surface: value 'plane' is not allowed with "
                            "-mpm_dim 3; 3D uses the principal surface")
        self.principal = dim == 3 or get("mpm_tresca_surface") == "principal"
        self.band_factor = 1.0  # t/h on a coarser grid (adopt_grid)
        self.beta_max = self.beta

    def adopt_grid(self, h):
        """Mesh-independent softening (seed §3.4.2): the plastic shear strain of a band
        that the grid resolves as one cell of width h > t is xi_h = xi_t t/h for the same
        slip, so the strength degrades over the same slip if xi_95 becomes xi_95 t/h."""
        self.band_factor = self.band / h if 0.0 < self.band < h else 1.0

    def _row(self):
        return np.array([[self.su_ref, self.beta, self.rate_ref, 1.0 / self.sensitivity,
                          self.xi95 * self.band_factor]])

    def own_fields(self):
        gap = [("tension_gap", 1, REAL)] if self.gap else []
        return super().own_fields() + [("shear_strain_rate", 1, REAL)] + gap

    def check_profile(self, param, values, option):
        """A profile of a parameter that switches an effect on reads the options that
        effect needs (the rate effect's reference rate, the softening's xi_95, a and b)."""
        super().check_profile(param, values, option)
        if param == "tresca_beta":
            self.beta_max = max(self.beta_max, float(np.max(values)))
            if self.beta == 0.0:
                self.rate_ref = self._get("mpm_tresca_rate_ref")
                self.rate_modulus = self._get("mpm_tresca_rate_modulus")
        if param == "tresca_sensitivity" and self.sensitivity == 1.0:
            self.xi95 = self._get("mpm_tresca_xi95")
            self.band = self._get("mpm_tresca_band_thickness")
        if param == "tresca_water_content" and self.a is None:
            self.a, self.b = self._get("mpm_tresca_a"), self._get("mpm_tresca_b")
        if param in ("tresca_a", "tresca_b") and self.water_content == 0.0 \
                and "tresca_water_content" not in self.profiled:
            raise UserError(f"option -{option}: not used by this run (a and b give s_u from "
                            "the water content: set or profile tresca_water_content first)")

    def set_own_profiles(self, rows, values):
        if not self.profiled - {"E", "nu", "density"}:
            return
        n = rows.local_size
        col = {p: np.full(n, v) for p, v in zip(PARAMS, self._row()[0], strict=True)}
        if "tresca_su" in values:
            col["tresca_su"] = values["tresca_su"]
        elif {"tresca_water_content", "tresca_a", "tresca_b"} & set(values):
            w = values.get("tresca_water_content", np.full(n, self.water_content))
            a = values.get("tresca_a", np.full(n, self.a))
            b = values.get("tresca_b", np.full(n, self.b))
            col["tresca_su"] = a * (w / 100.0) ** (-b)  # eq. 69, w in %
        for p in ("tresca_beta", "tresca_rate_ref", "tresca_xi95"):
            if p in values:
                col[p] = values[p]
        if "tresca_xi95" in values:
            col["tresca_xi95"] = values["tresca_xi95"] * self.band_factor
        if "tresca_sensitivity" in values:
            col["tresca_sensitivity"] = 1.0 / values["tresca_sensitivity"]
        with rows.access("tresca_params") as prm:
            for k, p in enumerate(PARAMS):
                prm[:, k] = col[p]

    def update(self, particles, L, dt):
        if L is None:
            return
        if self.dim == 3:
            with particles.access("F", "stress", "plastic_shear_strain",
                                  "shear_strain_rate") as (F, s, xi, rate), \
                    self.lame(particles) as lame, self.parameters(particles) as prm:
                _update_principal_3d(L, dt, lame, prm, self.rate_modulus, F, s, xi, rate,
                                     self.tension)
            return
        names = ["F", "stress", "stress_zz", "plastic_shear_strain", "shear_strain_rate"]
        with particles.access(*names, *(["tension_gap"] if self.gap else [])) as views, \
                self.lame(particles) as lame, self.parameters(particles) as prm:
            F, s, szz, xi, rate = views[:5]
            gap = views[5] if self.gap else np.zeros((0, 1))
            kernel = _update_principal if L.shape[1] > 4 or self.principal else _update
            kernel(L, dt, lame, prm, self.rate_modulus, F, s, szz, xi, rate, self.tension,
                   gap)

    @property
    def dilation_model(self):
        """Whether ``wave_dilation`` differs from max det F (an opened tension gap)."""
        return self.gap

    def wave_dilation(self, particles):
        """This rank's largest dilation for the P-wave speed c_0 sqrt(J) of the time step
        (-mpm_cfl_density current): det F, of an opened particle only its elastic part
        (``_gap_dilation``)."""
        if not self.gap:
            return super().wave_dilation(particles)
        if particles.local_size == 0:
            return 1.0
        with particles.access("F", "tension_gap") as (F, gap), self.lame(particles) as lame:
            ratio = lame[:, 1] / (lame[:, 0] + 2.0 * lame[:, 1])
            return float(_gap_dilation(F, gap, ratio))

    def implicit_error(self):
        """Why the implicit stepper cannot use this configuration, or None."""
        if self.beta_max > 0.0:
            return (f"option -mpm_tresca_beta: value {self.beta_max:g} is not allowed with "
                    "-mpm_stepper implicit (no strain rate in a quasi-static step); use 0")
        if self.tension != float("inf"):
            return (f"option -mpm_tresca_tension: value {self.tension:g} is not allowed with "
                    "-mpm_stepper implicit (its return has no cut-off); leave it unset")
        return None

    def trial_kernel(self, *args):
        (_trial_implicit_principal if self.principal else _trial_implicit)(*args)

    @staticmethod
    def trial_kernel_3d(*args):
        _trial_implicit_3d(*args)

    def describe(self) -> dict:
        d = super().describe()
        d.update({"su_ref": self.su_ref, "beta": self.beta, "rate_ref": self.rate_ref,
                  "rate_modulus": self.rate_modulus, "sensitivity": self.sensitivity,
                  "xi95": self.xi95, "band_thickness": self.band,
                  "xi95_effective": self.xi95 * self.band_factor,
                  "surface": "principal" if self.principal else "plane",
                  "tension_gap": bool(self.gap)})
        return d


# ------------------------------------------------------------------------- implicit
@nb.njit(cache=True)
def _trial_implicit(H, lame, prm, stress_n, szz_n, xi_n, stress, szz, xi, tangent):
    """Small-strain trial for the implicit stepper: sigma = sigma^n + C:sym(H), the in-plane
    Tresca return of ``_update`` (no spin, no rate effect), and the consistent tangent
    d sigma / d H (n, 16) of the return: with n = s_tr / tau_tr, f = tau / tau_tr and
    k = s_u' / (s_u' + G) (0 for perfect plasticity), ds = [f I + (k - f) n n^T] ds_tr."""
    for p in range(H.shape[0]):
        q = row(lame, p)
        lam, mu = lame[q, 0], lame[q, 1]
        q = row(prm, p)
        su_ref, inv_st, xi95 = prm[q, 0], prm[q, 3], prm[q, 4]
        d00, d11 = H[p, 0], H[p, 3]
        d01 = 0.5 * (H[p, 1] + H[p, 2])
        tr = d00 + d11
        a = stress_n[p, 0] + lam * tr + 2.0 * mu * d00
        b = stress_n[p, 3] + lam * tr + 2.0 * mu * d11
        c = stress_n[p, 1] + 2.0 * mu * d01
        szz[p, 0] = szz_n[p, 0] + lam * tr
        sx, sy, sxy, dxi, f, tau, sd, c = _tresca_return(a, b, c, mu, su_ref, xi_n[p, 0],
                                                         inv_st, xi95)
        xi[p, 0] = xi_n[p, 0] + dxi
        m00, m01, m11 = 1.0, 0.0, 1.0
        if f < 1.0:
            dsu = su_ref * _softening(xi[p, 0], inv_st, xi95)[1]
            k = dsu / (dsu + mu) if dsu + mu != 0.0 else 0.0
            nx, ny = sd / tau, c / tau
            m00 = f + (k - f) * nx * nx
            m01 = (k - f) * nx * ny
            m11 = f + (k - f) * ny * ny
        stress[p, 0] = sx
        stress[p, 3] = sy
        stress[p, 1] = sxy
        stress[p, 2] = sxy
        # d mean = (lam + mu)(dH0 + dH3); d sd_tr = mu (dH0 - dH3); d c_tr = mu (dH1 + dH2)
        for j in range(4):
            dm = (lam + mu) if j == 0 or j == 3 else 0.0
            dsd_tr = mu if j == 0 else (-mu if j == 3 else 0.0)
            dc_tr = mu if j == 1 or j == 2 else 0.0
            dsd = m00 * dsd_tr + m01 * dc_tr
            dc = m01 * dsd_tr + m11 * dc_tr
            tangent[p, 0 * 4 + j] = dm + dsd
            tangent[p, 3 * 4 + j] = dm - dsd
            tangent[p, 1 * 4 + j] = dc
            tangent[p, 2 * 4 + j] = dc


@nb.njit(cache=True)
def _trial_implicit_principal(H, lame, prm, stress_n, szz_n, xi_n, stress, szz, xi, tangent):
    """``_trial_implicit`` on the principal surface: the small-strain trial (xx, yy, zz, xy),
    the Mohr-Coulomb principal return with c = s_u(xi^n) (the step's lagged softening, as
    Mohr-Coulomb's), phi = psi = 0, and its consistent tangent M C_H."""
    out = np.empty(4)
    M = np.empty((4, 4))
    CH = np.zeros((4, 4))  # d trial (xx, yy, zz, xy) / d H (00, 01, 10, 11)
    for p in range(H.shape[0]):
        q = row(lame, p)
        lam, mu = lame[q, 0], lame[q, 1]
        q = row(prm, p)
        a, b, z, c = small_strain_trial(H, lam, mu, stress_n, szz_n, p)
        su = prm[q, 0] * _softening(xi_n[p, 0], prm[q, 3], prm[q, 4])[0]
        _, dxi = mc_return(a, b, z, c, lam, mu, su, 0.0, 1.0, 0.0, np.inf, out, M)
        stress[p, 0], stress[p, 3], szz[p, 0] = out[0], out[1], out[2]
        stress[p, 1] = stress[p, 2] = out[3]
        xi[p, 0] = xi_n[p, 0] + dxi
        return_tangent(M, lam, mu, CH, tangent, p)


@nb.njit(cache=True)
def _trial_implicit_3d(H, lame, prm, stress_n, xi_n, stress, xi, tangent):
    """``_trial_implicit_principal`` in 3D: mohr_coulomb.principal_trial_3d with
    c = s_u(xi^n), phi = psi = 0 and no tension cut-off."""
    principal_trial_3d(_su_law, H, lame, prm, stress_n, xi_n, stress, xi, tangent)


@nb.njit(inline="always")
def _su_law(prm, q, xi):
    """The principal_trial_3d strength of Tresca: (s_u(xi), sin 0, cos 0, sin 0, inf)."""
    return prm[q, 0] * _softening(xi, prm[q, 3], prm[q, 4])[0], 0.0, 1.0, 0.0, np.inf
