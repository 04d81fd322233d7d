"""Eigenvalues and eigenvectors of a symmetric 3 x 3 tensor for the 3D principal-stress
returns (petscmpm.materials.mohr_coulomb): closed-form eigenvalues for the yield check of
every point, cyclic Jacobi rotations for the eigenvectors of the points that yield.

Eigenvalues (Smith 1961, "Eigenvalues of a symmetric 3 x 3 matrix", Comm. ACM 4(4) 168):
with q = tr A / 3, p = sqrt(|A - q I|^2 / 6), B = (A - q I) / p and r = det B / 2,
    lambda_k = q + 2 p cos(acos(r) / 3 + 2 pi k / 3),  k = 0, 2, 1 (descending).
Jacobi (Golub & Van Loan, "Matrix Computations", 4th ed., §8.5.2): each rotation in the
plane (i, j) with theta = (a_jj - a_ii) / (2 a_ij), t = sign(theta) / (|theta| +
sqrt(theta^2 + 1)), c = 1 / sqrt(t^2 + 1), s = t c annihilates a_ij; sweeps until the
off-diagonal part is below 1e-30 of the whole (quadratic convergence: 3-5 sweeps).
"""

from __future__ import annotations

import math

import numba as nb


@nb.njit(cache=True, inline="always")
def eigenvalues(a00, a11, a22, a01, a02, a12):
    """The eigenvalues of the symmetric tensor, largest first (Smith 1961)."""
    off = a01 * a01 + a02 * a02 + a12 * a12
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * off
    if p2 <= 1e-300:
        return q, q, q
    p = math.sqrt(p2 / 6.0)
    detb = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02)
            + a02 * (a01 * a12 - b11 * a02))
    r = min(1.0, max(-1.0, 0.5 * detb / (p * p * p)))
    phi = math.acos(r) / 3.0
    e0 = q + 2.0 * p * math.cos(phi)
    e2 = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    return e0, 3.0 * q - e0 - e2, e2


@nb.njit(cache=True, inline="always")
def jacobi(A, V):
    """Diagonalise the symmetric 3 x 3 array ``A`` in place (its eigenvalues end on the
    diagonal) and set the columns of ``V`` to the eigenvectors: A_in = V diag(A) V^T."""
    for i in range(3):
        for j in range(3):
            V[i, j] = 1.0 if i == j else 0.0
    for _sweep in range(30):
        off = A[0, 1] * A[0, 1] + A[0, 2] * A[0, 2] + A[1, 2] * A[1, 2]
        diag = A[0, 0] * A[0, 0] + A[1, 1] * A[1, 1] + A[2, 2] * A[2, 2]
        if off <= 1e-30 * (diag + off) or off == 0.0:
            return
        for p, q in ((0, 1), (0, 2), (1, 2)):
            apq = A[p, q]
            if apq == 0.0:
                continue
            theta = (A[q, q] - A[p, p]) / (2.0 * apq)
            t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + math.sqrt(theta * theta + 1.0))
            c = 1.0 / math.sqrt(t * t + 1.0)
            s = t * c
            for k in range(3):  # columns p, q of A J and of V J
                akp, akq = A[k, p], A[k, q]
                A[k, p] = c * akp - s * akq
                A[k, q] = s * akp + c * akq
                vkp, vkq = V[k, p], V[k, q]
                V[k, p] = c * vkp - s * vkq
                V[k, q] = s * vkp + c * vkq
            for k in range(3):  # rows p, q of J^T (A J)
                apk, aqk = A[p, k], A[q, k]
                A[p, k] = c * apk - s * aqk
                A[q, k] = s * apk + c * aqk
