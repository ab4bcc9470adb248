//! The regularised, weighted least squares over accumulated normal equations, with lower bounds
//! kept by an active set (a parameter that comes out below its bound is fixed there and the rest
//! re-solved).

use super::normal::Segment;
use nalgebra::{DMatrix, DVector};

/// The problem's fixed parts (scaled parameters).
#[derive(Clone, Copy, Debug)]
pub(super) struct LeastSquares<'a> {
    /// The URDF's values, toward which the fit is regularised.
    pub z_nom: &'a DVector<f64>,
    /// Lower bounds (`None`: unbounded).
    pub lower: &'a [Option<f64>],
    /// `λ = regularization · trace(N)/p`.
    pub regularization: f64,
}

impl LeastSquares<'_> {
    /// `Σ_j w_j² N_j`.
    pub fn weighted_unregularized(&self, seg: &Segment, weights: &[f64]) -> DMatrix<f64> {
        seg.weighted_normal(self.z_nom.len(), weights)
    }

    /// The regularised normal matrix `H = Σ w² N_j + λ·1`, `g = Σ w² r_j + λ·z_nom` and `λ`,
    /// at delay `d`.
    pub fn weighted(
        &self,
        seg: &Segment,
        d: usize,
        weights: &[f64],
    ) -> (DMatrix<f64>, DVector<f64>, f64) {
        let np = self.z_nom.len();
        let mut h = self.weighted_unregularized(seg, weights);
        let mut g = seg.weighted_rhs(np, d, weights);
        let lam = self.regularization * h.trace().max(1e-300) / np as f64;
        for c in 0..np {
            h[(c, c)] += lam;
        }
        g += self.z_nom * lam;
        (h, g, lam)
    }

    /// Minimises `½ zᵀHz − gᵀz` with the lower bounds: returns z and the indices on a bound.
    pub fn active_set(&self, h: &DMatrix<f64>, g: &DVector<f64>) -> (DVector<f64>, Vec<usize>) {
        let np = self.z_nom.len();
        let mut fixed: Vec<Option<f64>> = vec![None; np];
        let mut z = self.z_nom.clone();
        for _ in 0..=np {
            let free: Vec<usize> = (0..np).filter(|&c| fixed[c].is_none()).collect();
            let nf = free.len();
            let mut a = DMatrix::zeros(nf, nf);
            let mut b = DVector::zeros(nf);
            for (i, &ci) in free.iter().enumerate() {
                b[i] = g[ci];
                for (k, &ck) in free.iter().enumerate() {
                    a[(i, k)] = h[(ci, ck)];
                }
                for c in 0..np {
                    if let Some(v) = fixed[c] {
                        b[i] -= h[(ci, c)] * v;
                    }
                }
            }
            let sol = a
                .clone()
                .cholesky()
                .map(|ch| ch.solve(&b))
                .or_else(|| a.clone().lu().solve(&b))
                .unwrap_or_else(|| DVector::from_fn(nf, |i, _| self.z_nom[free[i]]));
            for (i, &ci) in free.iter().enumerate() {
                z[ci] = sol[i];
            }
            for c in 0..np {
                if let Some(v) = fixed[c] {
                    z[c] = v;
                }
            }
            let mut violated = false;
            for &ci in &free {
                if let Some(lb) = self.lower[ci] {
                    if z[ci] < lb {
                        fixed[ci] = Some(lb);
                        violated = true;
                    }
                }
            }
            if !violated {
                break;
            }
        }
        let bound = (0..np).filter(|&c| fixed[c].is_some()).collect();
        (z, bound)
    }

    /// Pass 1 unweighted; pass 2 weighted by each joint's residual RMS after pass 1 (bounded to
    /// a ratio of 100). Returns the pass-2 solution and the weights.
    pub fn two_pass(&self, seg: &Segment, d: usize) -> (DVector<f64>, Vec<f64>) {
        let n = seg.nj.len();
        let ones = vec![1.0; n];
        let (h, g, _) = self.weighted(seg, d, &ones);
        let (z1, _) = self.active_set(&h, &g);
        let e1: Vec<f64> = (0..n)
            .map(|j| (seg.rss(d, j, &z1) / seg.m.max(1) as f64).sqrt())
            .collect();
        let emax = e1.iter().cloned().fold(0.0, f64::max);
        let weights: Vec<f64> = if emax > 0.0 {
            e1.iter().map(|&e| 1.0 / e.max(emax / 100.0)).collect()
        } else {
            ones
        };
        let (h, g, _) = self.weighted(seg, d, &weights);
        let (z, _) = self.active_set(&h, &g);
        (z, weights)
    }
}
