/* emfield — dipole coupling, first-order scattering, ideal inversion. */
#include "physics/emfield.h"

#include "core/tcmath.h"

#include <string.h>

static void m3_identity(double M[9])
{
    static const double I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    memcpy(M, I, sizeof I);
}

static int m3_finite(const double M[9])
{
    for (int i = 0; i < 9; i++)
        if (!isfinite(M[i]))
            return 0;
    return 1;
}

tc_vec3 tcp_hemisphere_axis(int hemisphere)
{
    switch (hemisphere) {
    case TCP_HEMI_PX: return tc_v3(1, 0, 0);
    case TCP_HEMI_NX: return tc_v3(-1, 0, 0);
    case TCP_HEMI_PY: return tc_v3(0, 1, 0);
    case TCP_HEMI_NY: return tc_v3(0, -1, 0);
    case TCP_HEMI_PZ: return tc_v3(0, 0, 1);
    default: return tc_v3(0, 0, -1);
    }
}

int tcp_dipole_coupling(tc_vec3 r, double F[9])
{
    double d = tc_v3_norm(r);
    /* Below a micro-inch the field is numerically meaningless (and infinite at 0). */
    if (!(d > 1e-6) || !isfinite(d))
        return TC_ERR_ARG;
    double u[3] = {r.x / d, r.y / d, r.z / d};
    double s = 1.0 / (d * d * d);
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            F[3 * i + j] = s * (3.0 * u[i] * u[j] - (i == j ? 1.0 : 0.0));
    return TC_OK;
}

void tcp_sphere_permeable(double a, double mu_r, double A[9])
{
    memset(A, 0, 9 * sizeof(double));
    A[0] = A[4] = A[8] = a * a * a * (mu_r - 1.0) / (mu_r + 2.0);
}

void tcp_sphere_conducting(double a, double A[9])
{
    memset(A, 0, 9 * sizeof(double));
    A[0] = A[4] = A[8] = -0.5 * a * a * a;
}

void tcp_field_init(tcp_field *field)
{
    memset(field, 0, sizeof *field);
    m3_identity(field->G);
    m3_identity(field->C);
}

int tcp_field_add_scatterer(tcp_field *field, tc_vec3 c, const double A[9], double radius)
{
    if (field->nscat >= TCP_FIELD_MAX_SCATTERERS || !tc_v3_finite(c) || !m3_finite(A))
        return TC_ERR_ARG;
    tcp_scatterer *s = &field->scat[field->nscat++];
    s->c = c;
    memcpy(s->A, A, sizeof s->A);
    s->radius = radius;
    return TC_OK;
}

int tcp_field_add_plane(tcp_field *field, tc_vec3 p0, tc_vec3 n, double kappa, int conducting)
{
    double len = tc_v3_norm(n);
    if (field->nimage >= TCP_FIELD_MAX_IMAGES || !(len > 0) || !tc_v3_finite(p0) || !isfinite(kappa))
        return TC_ERR_ARG;
    n = tc_v3_scale(n, 1.0 / len);
    tcp_image *im = &field->image[field->nimage++];
    /* Mirror of the transmitter origin: the image transmitter sits behind the plane. */
    im->c = tc_v3_scale(n, 2.0 * tc_v3_dot(p0, n));
    double nv[3] = {n.x, n.y, n.z};
    double sign = conducting ? kappa : -kappa;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            im->K[3 * i + j] = sign * ((i == j ? 1.0 : 0.0) - 2.0 * nv[i] * nv[j]);
    return TC_OK;
}

int tcp_field_coupling(const tcp_field *field, tc_vec3 r, double out_F[9])
{
    double F[9], T[9], U[9];
    if (tcp_dipole_coupling(r, F) != TC_OK)
        return TC_ERR_ARG;
    for (int k = 0; k < field->nscat; k++) {
        const tcp_scatterer *s = &field->scat[k];
        tc_vec3 d = tc_v3_sub(r, s->c);
        if (tc_v3_norm(d) < s->radius)
            return TC_ERR_ARG; /* sensor inside the metal */
        if (tcp_dipole_coupling(d, T) != TC_OK || tcp_dipole_coupling(s->c, U) != TC_OK)
            return TC_ERR_ARG;
        /* F(r - c) A F(c): coil field at c induces A F(c), which radiates to r. */
        tc_m3_mul(s->A, U, U);
        tc_m3_mul(T, U, U);
        for (int i = 0; i < 9; i++)
            F[i] += U[i];
    }
    for (int k = 0; k < field->nimage; k++) {
        const tcp_image *im = &field->image[k];
        if (tcp_dipole_coupling(tc_v3_sub(r, im->c), T) != TC_OK)
            return TC_ERR_ARG;
        tc_m3_mul(T, im->K, T);
        for (int i = 0; i < 9; i++)
            F[i] += T[i];
    }
    tc_m3_mul(F, field->G, out_F);
    return TC_OK;
}

int tcp_field_measure(const tcp_field *field, tc_vec3 r, const double R[9], double out_S[9])
{
    double F[9], Rt[9];
    int rc = tcp_field_coupling(field, r, F);
    if (rc != TC_OK)
        return rc;
    tc_m3_transpose(R, Rt);
    tc_m3_mul(Rt, F, F);
    tc_m3_mul(field->C, F, out_S);
    return TC_OK;
}

int tcp_solve_ideal(const double S[9], int hemisphere, tc_vec3 *out_r, double out_R[9])
{
    double St[9], StS[9], evals[3], V[9];
    if (!m3_finite(S))
        return TC_ERR_ARG;
    tc_m3_transpose(S, St);
    tc_m3_mul(St, S, StS);
    if (tc_eigsym3(StS, evals, V) != 0)
        return TC_ERR_NUMERIC;
    double lmax = evals[2];
    if (!(lmax > 0) || !isfinite(lmax))
        return TC_ERR_ARG;
    /* SᵀS = F² has eigenvalue 4/|r|⁶ along r̂. */
    tc_vec3 u = tc_v3(V[2], V[5], V[8]);
    double un = tc_v3_norm(u);
    if (!(un > 0))
        return TC_ERR_NUMERIC;
    u = tc_v3_scale(u, 1.0 / un);
    if (tc_v3_dot(u, tcp_hemisphere_axis(hemisphere)) < 0)
        u = tc_v3_scale(u, -1.0);
    double d = pow(4.0 / lmax, 1.0 / 6.0);
    /* F⁻¹ = |r|³ (3/2 r̂r̂ᵀ - I), so Rᵀ = S F⁻¹. */
    double uv[3] = {u.x, u.y, u.z}, Finv[9], M[9], Mt[9];
    double d3 = d * d * d;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            Finv[3 * i + j] = d3 * (1.5 * uv[i] * uv[j] - (i == j ? 1.0 : 0.0));
    tc_m3_mul(S, Finv, M);
    tc_m3_transpose(M, Mt);
    if (!m3_finite(Mt) || tc_nearest_rotation(Mt, out_R) != 0)
        return TC_ERR_NUMERIC;
    *out_r = tc_v3_scale(u, d);
    return TC_OK;
}
