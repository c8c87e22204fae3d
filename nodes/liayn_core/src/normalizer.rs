//! Running observation statistics for the actor and critic inputs (docs/method.md "Observations and demonstrations"):
//! mean and variance over every observation seen, mergeable across workers (Chan et al.'s
//! parallel update), and `clip((x - mean) / std, -5, 5)` with `std = sqrt(var + 1e-8)`.
//!
//! ```text
//! merge (n_a, m_a, M2_a) with (n_b, m_b, M2_b):   n = n_a + n_b,  delta = m_b - m_a
//! m  = m_a + delta n_b / n,     M2 = M2_a + M2_b + delta^2 n_a n_b / n,   var = M2 / n
//! ```

use candle_core::Tensor;
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// The clip of normalised observations, 5.
pub const NORMALIZER_CLIP: f64 = 5.0;
const VAR_EPS: f64 = 1e-8;
/// A dimension whose variance is at most this never varied in the data (InvertedDoublePendulum's
/// constraint forces are exactly 0 under MuJoCo >= 2).
pub const CONSTANT_VAR: f64 = 1e-12;

/// Running mean and variance per dimension.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunningMeanStd {
    count: f64,
    mean: Vec<f64>,
    m2: Vec<f64>,
}

impl RunningMeanStd {
    pub fn new(dim: usize) -> Self {
        RunningMeanStd {
            count: 0.0,
            mean: vec![0.0; dim],
            m2: vec![0.0; dim],
        }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }
    pub fn count(&self) -> f64 {
        self.count
    }
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }
    /// Population variance (0 before any data).
    pub fn var(&self) -> Vec<f64> {
        self.m2
            .iter()
            .map(|m| {
                if self.count > 0.0 {
                    m / self.count
                } else {
                    0.0
                }
            })
            .collect()
    }
    /// `sqrt(var + 1e-8)`.
    pub fn std(&self) -> Vec<f64> {
        self.var().iter().map(|v| (v + VAR_EPS).sqrt()).collect()
    }

    /// Adds a batch of rows (flat, row-major).
    pub fn update(&mut self, rows: &[f32]) -> Result<()> {
        let d = self.dim();
        if d == 0 || !rows.len().is_multiple_of(d) {
            return Err(Error::Shape {
                context: "RunningMeanStd::update",
                expected: format!("a multiple of {d}"),
                got: rows.len().to_string(),
            });
        }
        let n = rows.len() / d;
        if n == 0 {
            return Ok(());
        }
        let mut batch = RunningMeanStd::new(d);
        batch.count = n as f64;
        for row in rows.chunks_exact(d) {
            for (m, &x) in batch.mean.iter_mut().zip(row) {
                *m += x as f64;
            }
        }
        batch.mean.iter_mut().for_each(|m| *m /= n as f64);
        for row in rows.chunks_exact(d) {
            for ((m2, &m), &x) in batch.m2.iter_mut().zip(&batch.mean).zip(row) {
                *m2 += (x as f64 - m).powi(2);
            }
        }
        self.merge(&batch)
    }

    /// Folds in the statistics of another worker.
    pub fn merge(&mut self, other: &RunningMeanStd) -> Result<()> {
        if other.dim() != self.dim() {
            return Err(Error::Shape {
                context: "RunningMeanStd::merge",
                expected: self.dim().to_string(),
                got: other.dim().to_string(),
            });
        }
        if other.count == 0.0 {
            return Ok(());
        }
        let n = self.count + other.count;
        for i in 0..self.dim() {
            let delta = other.mean[i] - self.mean[i];
            self.mean[i] += delta * other.count / n;
            self.m2[i] += other.m2[i] + delta * delta * self.count * other.count / n;
        }
        self.count = n;
        Ok(())
    }

    /// The dimensions that never varied: variance at most [`CONSTANT_VAR`] after two or more
    /// observations (none before).
    pub fn constant_dims(&self) -> Vec<bool> {
        let seen = self.count >= 2.0;
        self.var().iter().map(|&v| seen && v <= CONSTANT_VAR).collect()
    }

    /// These statistics with every constant dimension made infinitely wide, for diagnostics
    /// only: normalising still maps such a dimension to 0 (its values sit at the mean), but
    /// its derivative `1 / std` becomes 0 instead of `1 / sqrt(1e-8) = 1e4`, so a Jacobian
    /// through the normaliser leaves out the directions in which the state never moves.
    pub fn without_constant_dims(&self) -> RunningMeanStd {
        let mut out = self.clone();
        for (m2, constant) in out.m2.iter_mut().zip(self.constant_dims()) {
            if constant {
                *m2 = f64::INFINITY;
            }
        }
        out
    }

    /// `clip((x - mean) / std, -5, 5)` of rows (flat, row-major).
    pub fn normalize(&self, rows: &[f32]) -> Vec<f32> {
        self.normalize_rows(rows, self.dim())
    }

    /// Rows of `row_len >= dim` values: the first `dim` columns normalised, the rest (the
    /// absorbing flag of wrapped states) copied as they are.
    pub fn normalize_rows(&self, rows: &[f32], row_len: usize) -> Vec<f32> {
        let (d, mean, std) = (self.dim(), &self.mean, self.std());
        let mut out = Vec::with_capacity(rows.len());
        for row in rows.chunks_exact(row_len.max(1)) {
            for (j, &x) in row.iter().enumerate() {
                out.push(if j < d {
                    ((x as f64 - mean[j]) / std[j]).clamp(-NORMALIZER_CLIP, NORMALIZER_CLIP) as f32
                } else {
                    x
                });
            }
        }
        out
    }

    /// The same on a `[B, dim]` tensor (no gradient is needed through it).
    pub fn normalize_tensor(&self, x: &Tensor) -> Result<Tensor> {
        let (dt, dev) = (x.dtype(), x.device());
        let m = Tensor::from_slice(&self.mean, (1, self.dim()), dev)?.to_dtype(dt)?;
        let s = Tensor::from_slice(&self.std(), (1, self.dim()), dev)?.to_dtype(dt)?;
        Ok(x.broadcast_sub(&m)?
            .broadcast_div(&s)?
            .clamp(-NORMALIZER_CLIP, NORMALIZER_CLIP)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::*;
    use candle_core::{DType, Device};

    fn data(n: usize, seed: u64) -> Vec<f32> {
        let t = (randn(&[n, 3], 2.0, &mut rng(seed)) + 7.0).unwrap();
        to_vec(&t).into_iter().map(|x| x as f32).collect()
    }

    #[test]
    fn constant_dimensions_normalise_to_zero_with_a_zero_derivative_in_the_diagnostic_view() {
        let mut rms = RunningMeanStd::new(3);
        assert_eq!(rms.constant_dims(), vec![false; 3], "no data: nothing is known constant");
        // Column 1 never moves (a constraint force), columns 0 and 2 do.
        let rows: Vec<f32> = (0..50).flat_map(|i| [i as f32 * 0.1, 0.0, (i as f32).sin()]).collect();
        rms.update(&rows).unwrap();
        assert_eq!(rms.constant_dims(), vec![false, true, false]);
        let view = rms.without_constant_dims();
        assert_eq!(view.normalize(&rows[..3]), rms.normalize(&rows[..3]));
        let s = Tensor::from_slice(&rows, (50, 3), &Device::Cpu).unwrap();
        let (z, dz) = crate::forward_model::standardize_state(&s, &rms).unwrap();
        let (zv, dzv) = crate::forward_model::standardize_state(&s, &view).unwrap();
        assert_eq!(to_vec(&z), to_vec(&zv));
        let (dz, dzv) = (to_vec(&dz), to_vec(&dzv));
        for r in 0..50 {
            assert!((dz[3 * r + 1] - 1e4).abs() < 1.0, "{}", dz[3 * r + 1]);
            assert_eq!(dzv[3 * r + 1], 0.0);
            assert_eq!((dzv[3 * r], dzv[3 * r + 2]), (dz[3 * r], dz[3 * r + 2]));
        }
    }

    #[test]
    fn merged_workers_equal_the_statistics_of_the_whole_batch() {
        let (a, b, c) = (data(50, 1), data(7, 2), data(300, 3));
        let mut w1 = RunningMeanStd::new(3);
        w1.update(&a).unwrap();
        w1.update(&b).unwrap();
        let mut w2 = RunningMeanStd::new(3);
        w2.update(&c).unwrap();
        w1.merge(&w2).unwrap();
        let all: Vec<f32> = a.iter().chain(&b).chain(&c).copied().collect();
        let n = (all.len() / 3) as f64;
        for d in 0..3 {
            let col: Vec<f64> = all.iter().skip(d).step_by(3).map(|&x| x as f64).collect();
            let mean = col.iter().sum::<f64>() / n;
            let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
            assert!((w1.mean()[d] - mean).abs() < 1e-9, "mean {d}");
            assert!((w1.var()[d] - var).abs() < 1e-9, "var {d}");
        }
        assert_eq!(w1.count(), n);
        assert!((w1.var()[0] - 4.0).abs() < 0.8);
    }

    #[test]
    fn normalisation_standardises_and_clips() {
        let mut s = RunningMeanStd::new(3);
        s.update(&data(5000, 4)).unwrap();
        let z = s.normalize(&data(5000, 5));
        let m = z.iter().map(|&x| x as f64).sum::<f64>() / z.len() as f64;
        assert!(m.abs() < 0.05);
        let far = s.normalize(&[1e6, -1e6, 7.0]);
        assert_eq!(&far[..2], &[5.0, -5.0]);
        let t = Tensor::from_vec(vec![1e6f32, -1e6, 7.0], (1, 3), &Device::Cpu).unwrap();
        let zt = s
            .normalize_tensor(&t)
            .unwrap()
            .to_dtype(DType::F32)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert_close(
            &zt.iter().map(|&x| x as f64).collect::<Vec<_>>(),
            &far.iter().map(|&x| x as f64).collect::<Vec<_>>(),
            1e-5,
            1e-5,
            "tensor path",
        );
        assert!(s.update(&[1.0, 2.0]).is_err());
        // Wrapped states: the flag column passes through.
        let wrapped = s.normalize_rows(&[1e6, -1e6, 7.0, 1.0], 4);
        assert_eq!(&wrapped[..3], &far[..]);
        assert_eq!(wrapped[3], 1.0);
    }
}
