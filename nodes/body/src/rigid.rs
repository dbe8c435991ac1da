//! Small fixed-size rigid-body maths in f64: 3×3 matrices, rigid transforms `[R | t]`,
//! Rodrigues' formula and the nearest rotation of a 3×3 matrix.

/// Row-major 3×3 matrix: `m[row][col]`.
pub type Mat3 = [[f64; 3]; 3];

pub const IDENTITY3: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

pub fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut out = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    out
}

pub fn transpose(a: &Mat3) -> Mat3 {
    let mut out = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = a[j][i];
        }
    }
    out
}

pub fn mat_vec(a: &Mat3, v: &[f64; 3]) -> [f64; 3] {
    [
        a[0][0] * v[0] + a[0][1] * v[1] + a[0][2] * v[2],
        a[1][0] * v[0] + a[1][1] * v[1] + a[1][2] * v[2],
        a[2][0] * v[0] + a[2][1] * v[1] + a[2][2] * v[2],
    ]
}

pub fn sub(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub fn add(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

pub fn det(a: &Mat3) -> f64 {
    a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1]) - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
}

/// A rigid (or general affine) transform `p ↦ rotation·p + translation`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid {
    pub rotation: Mat3,
    pub translation: [f64; 3],
}

impl Rigid {
    pub const IDENTITY: Rigid = Rigid { rotation: IDENTITY3, translation: [0.0; 3] };

    pub fn new(rotation: Mat3, translation: [f64; 3]) -> Self {
        Rigid { rotation, translation }
    }
    /// `self ∘ other`: apply `other` first.
    pub fn compose(&self, other: &Rigid) -> Rigid {
        Rigid {
            rotation: mat_mul(&self.rotation, &other.rotation),
            translation: add(&mat_vec(&self.rotation, &other.translation), &self.translation),
        }
    }
    pub fn apply(&self, p: &[f64; 3]) -> [f64; 3] {
        add(&mat_vec(&self.rotation, p), &self.translation)
    }
    /// Row-major 3×4 `[R | t]`.
    pub fn to_3x4(&self) -> [[f64; 4]; 3] {
        let r = &self.rotation;
        let t = &self.translation;
        [[r[0][0], r[0][1], r[0][2], t[0]], [r[1][0], r[1][1], r[1][2], t[1]], [r[2][0], r[2][1], r[2][2], t[2]]]
    }
}

/// Rotation matrix of a rotation vector (axis × angle, radians), by Rodrigues' formula.
pub fn rotation_from_rotvec(rotvec: &[f64; 3]) -> Mat3 {
    let angle = (rotvec[0] * rotvec[0] + rotvec[1] * rotvec[1] + rotvec[2] * rotvec[2]).sqrt();
    if angle < 1e-12 {
        // First-order expansion: I + [rotvec]×, exact to O(angle²) ≈ 1e-24.
        return [[1.0, -rotvec[2], rotvec[1]], [rotvec[2], 1.0, -rotvec[0]], [-rotvec[1], rotvec[0], 1.0]];
    }
    let k = [rotvec[0] / angle, rotvec[1] / angle, rotvec[2] / angle];
    let (s, c) = angle.sin_cos();
    let v = 1.0 - c;
    [
        [c + k[0] * k[0] * v, k[0] * k[1] * v - k[2] * s, k[0] * k[2] * v + k[1] * s],
        [k[1] * k[0] * v + k[2] * s, c + k[1] * k[1] * v, k[1] * k[2] * v - k[0] * s],
        [k[2] * k[0] * v - k[1] * s, k[2] * k[1] * v + k[0] * s, c + k[2] * k[2] * v],
    ]
}

/// Eigen-decomposition of a symmetric 3×3 matrix by cyclic Jacobi: (eigenvalues, eigenvectors as
/// columns), eigenvalues sorted in decreasing order.
pub fn symmetric_eigen(a: &Mat3) -> ([f64; 3], Mat3) {
    let mut m = *a;
    let mut v = IDENTITY3;
    for _sweep in 0..50 {
        let off = m[0][1] * m[0][1] + m[0][2] * m[0][2] + m[1][2] * m[1][2];
        let scale = m[0][0] * m[0][0] + m[1][1] * m[1][1] + m[2][2] * m[2][2];
        if off <= 1e-36 * scale.max(1e-300) {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if m[p][q] == 0.0 {
                continue;
            }
            let theta = (m[q][q] - m[p][p]) / (2.0 * m[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            // m ← Jᵀ m J with the Givens rotation J in the (p, q) plane.
            for k in 0..3 {
                let mkp = m[k][p];
                let mkq = m[k][q];
                m[k][p] = c * mkp - s * mkq;
                m[k][q] = s * mkp + c * mkq;
            }
            for k in 0..3 {
                let mpk = m[p][k];
                let mqk = m[q][k];
                m[p][k] = c * mpk - s * mqk;
                m[q][k] = s * mpk + c * mqk;
            }
            for row in v.iter_mut() {
                let vp = row[p];
                let vq = row[q];
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| m[j][j].total_cmp(&m[i][i]));
    let values = [m[order[0]][order[0]], m[order[1]][order[1]], m[order[2]][order[2]]];
    let mut vectors = [[0.0; 3]; 3];
    for (col, &src) in order.iter().enumerate() {
        for row in 0..3 {
            vectors[row][col] = v[row][src];
        }
    }
    (values, vectors)
}

/// The rotation nearest to `m` in the Frobenius norm (special orthogonal Procrustes):
/// `U·diag(1, 1, sign det(U Vᵀ))·Vᵀ` from the SVD `m = U S Vᵀ`. `None` when `m` is
/// (numerically) rank-deficient.
pub fn nearest_rotation(m: &Mat3) -> Option<Mat3> {
    let mtm = mat_mul(&transpose(m), m);
    let (s2, v) = symmetric_eigen(&mtm);
    if !(s2[2] > 1e-24 * s2[0].max(1e-300)) {
        return None;
    }
    // With u_k = M v_k / σ_k, the special Procrustes solution U·diag(1,1,det(UVᵀ))·Vᵀ equals
    // [u1, u2, u1×u2]·[v1, v2, v1×v2]ᵀ, which never divides by the smallest singular value.
    let column = |a: &Mat3, c: usize| [a[0][c], a[1][c], a[2][c]];
    let (v1, v2) = (column(&v, 0), column(&v, 1));
    let scale = |p: [f64; 3], f: f64| [p[0] * f, p[1] * f, p[2] * f];
    let u1 = scale(mat_vec(m, &v1), 1.0 / s2[0].sqrt());
    let u2 = scale(mat_vec(m, &v2), 1.0 / s2[1].sqrt());
    let us = [u1, u2, cross(&u1, &u2)];
    let vs = [v1, v2, cross(&v1, &v2)];
    let mut r = [[0.0; 3]; 3];
    for (row, r_row) in r.iter_mut().enumerate() {
        for (col, value) in r_row.iter_mut().enumerate() {
            *value = us[0][row] * vs[0][col] + us[1][row] * vs[1][col] + us[2][row] * vs[2][col];
        }
    }
    Some(r)
}

pub fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// The left Jacobian of SO(3) at rotation vector θ: `Exp(θ + dθ) = Exp(J_l(θ)·dθ)·Exp(θ)` to
/// first order, `J_l = I + (1 − cos φ)/φ²·[θ]× + (φ − sin φ)/φ³·[θ]×²` with φ = |θ|.
pub fn left_jacobian_so3(theta: &[f64; 3]) -> Mat3 {
    let phi2 = theta[0] * theta[0] + theta[1] * theta[1] + theta[2] * theta[2];
    let phi = phi2.sqrt();
    // Series below 1e-4 rad: the closed form loses digits to cancellation there.
    let (a, b) = if phi < 1e-4 {
        (0.5 - phi2 / 24.0, 1.0 / 6.0 - phi2 / 120.0)
    } else {
        ((1.0 - phi.cos()) / phi2, (phi - phi.sin()) / (phi2 * phi))
    };
    let k = [[0.0, -theta[2], theta[1]], [theta[2], 0.0, -theta[0]], [-theta[1], theta[0], 0.0]];
    let k2 = mat_mul(&k, &k);
    let mut out = IDENTITY3;
    for r in 0..3 {
        for c in 0..3 {
            out[r][c] += a * k[r][c] + b * k2[r][c];
        }
    }
    out
}
