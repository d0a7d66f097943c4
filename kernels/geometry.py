"""The paper's formulas, each once, as ``@wp.func``s shared by the kernels.

2D quantities use the x and y components of ``wp.vec3`` particle positions (2D scenes lie in z = 0),
so that one particle layout serves 2D and 3D.
"""

import warp as wp

# Normalisation of the triangle quality (paper eq. 3): 4*sqrt(3) makes the equilateral triangle 1.
# The printed 4/sqrt(3) gives 1/3 there.
TRIANGLE_QUALITY_SCALE = wp.constant(6.928203230275509)  # 4*sqrt(3)
# Tetrahedron quality (paper eq. 4): 12/sqrt(2) = 6*sqrt(2) makes the regular tetrahedron 1.
TET_QUALITY_SCALE = wp.constant(8.485281374238571)


@wp.func
def cross_2d(a: wp.vec3, b: wp.vec3):
    return a[0] * b[1] - a[1] * b[0]


@wp.func
def perp_2d(a: wp.vec3):
    """Rotates a by +90 degrees in the xy plane: cross_2d(a, b) == dot(perp_2d(a), b)."""
    return wp.vec3(-a[1], a[0], 0.0)


@wp.func
def air_triangle_c(p1: wp.vec3, p2: wp.vec3, p3: wp.vec3):
    """Air constraint value in 2D: C = (p2-p1) x (p3-p1), twice the signed area (seed eq. 1, signed)."""
    return cross_2d(p2 - p1, p3 - p1)


@wp.func
def air_triangle_grad1(p1: wp.vec3, p2: wp.vec3, p3: wp.vec3):
    """dC/dp1 of air_triangle_c."""
    return perp_2d(p3 - p2)


@wp.func
def air_triangle_grad2(p1: wp.vec3, p2: wp.vec3, p3: wp.vec3):
    """dC/dp2 of air_triangle_c."""
    return perp_2d(p1 - p3)


@wp.func
def air_triangle_grad3(p1: wp.vec3, p2: wp.vec3, p3: wp.vec3):
    """dC/dp3 of air_triangle_c."""
    return perp_2d(p2 - p1)


@wp.func
def triangle_quality(p1: wp.vec3, p2: wp.vec3, p3: wp.vec3):
    """q = 4*sqrt(3)*A/(l1^2+l2^2+l3^2) (paper eq. 3, normalised): 1 equilateral, < 0 inverted."""
    area = 0.5 * air_triangle_c(p1, p2, p3)
    e1 = p2 - p1
    e2 = p3 - p2
    e3 = p1 - p3
    l2 = e1[0] * e1[0] + e1[1] * e1[1] + e2[0] * e2[0] + e2[1] * e2[1] + e3[0] * e3[0] + e3[1] * e3[1]
    if l2 <= 0.0:
        return 0.0
    return TRIANGLE_QUALITY_SCALE * area / l2


@wp.func
def air_tet_c(p1: wp.vec3, p2: wp.vec3, p3: wp.vec3, p4: wp.vec3):
    """Air constraint value in 3D: C = det[p2-p1, p3-p1, p4-p1], six times the signed volume (eq. 2)."""
    return wp.dot(wp.cross(p2 - p1, p3 - p1), p4 - p1)


@wp.func
def tet_quality(p1: wp.vec3, p2: wp.vec3, p3: wp.vec3, p4: wp.vec3):
    """q = 12/sqrt(2) * V / l_rms^3 (paper eq. 4): 1 for the regular tetrahedron, < 0 inverted."""
    volume = air_tet_c(p1, p2, p3, p4) / 6.0
    s = (
        wp.length_sq(p2 - p1)
        + wp.length_sq(p3 - p1)
        + wp.length_sq(p4 - p1)
        + wp.length_sq(p3 - p2)
        + wp.length_sq(p4 - p2)
        + wp.length_sq(p4 - p3)
    )
    if s <= 0.0:
        return 0.0
    l_rms = wp.sqrt(s / 6.0)
    return TET_QUALITY_SCALE * volume / (l_rms * l_rms * l_rms)
