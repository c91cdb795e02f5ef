//! Running observation statistics (the parallel variance update of Chan et al. 1979, as
//! Stable-Baselines3's `RunningMeanStd`), turned into the network's own input normalisation so
//! that the saved policy, the estimator and the verifier all see raw observations.

use vigil_nn::Normalization;

/// Floor of the normalisation's standard deviation: an input that never varied in training
/// (a lidar ray that always read "free") must not blow up when it finally does.
const MIN_STD: f64 = 1e-2;

#[derive(Clone, Debug, PartialEq)]
pub struct RunningMeanStd {
    pub count: f64,
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
}

impl RunningMeanStd {
    /// Statistics over `dim` inputs, starting as mean 0, variance 1 with a pseudo-count of 1e-4
    /// (so the first batch dominates).
    pub fn new(dim: usize) -> Self {
        RunningMeanStd { count: 1e-4, mean: vec![0.0; dim], var: vec![1.0; dim] }
    }

    /// Merges a batch of row-major observations.
    pub fn update(&mut self, rows: &[f32]) {
        let d = self.mean.len();
        let n = (rows.len() / d) as f64;
        if n == 0.0 {
            return;
        }
        for j in 0..d {
            let column = rows.iter().skip(j).step_by(d).map(|v| *v as f64);
            let mean = column.clone().sum::<f64>() / n;
            let var = column.map(|v| (v - mean).powi(2)).sum::<f64>() / n;
            let delta = mean - self.mean[j];
            let total = self.count + n;
            let m2 = self.var[j] * self.count + var * n + delta * delta * self.count * n / total;
            self.mean[j] += delta * n / total;
            self.var[j] = m2 / total;
        }
        self.count += n;
    }

    /// The normalisation `(x − mean) / std` that a network applies before its first layer.
    pub fn normalization(&self) -> Normalization {
        Normalization {
            mean: self.mean.iter().map(|m| *m as f32).collect(),
            std: self.var.iter().map(|v| v.sqrt().max(MIN_STD) as f32).collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_merge_to_the_statistics_of_the_whole() {
        let data: Vec<f32> = (0..200).map(|i| ((i * 37) % 101) as f32 / 10.0).collect();
        let mut rms = RunningMeanStd::new(2);
        for chunk in data.chunks(14) {
            rms.update(chunk);
        }
        for j in 0..2 {
            let col: Vec<f64> = data.iter().skip(j).step_by(2).map(|v| *v as f64).collect();
            let mean = col.iter().sum::<f64>() / col.len() as f64;
            let var = col.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / col.len() as f64;
            assert!((rms.mean[j] - mean).abs() < 1e-4, "{} vs {mean}", rms.mean[j]);
            assert!((rms.var[j] - var).abs() < 1e-3, "{} vs {var}", rms.var[j]);
        }
    }
}
