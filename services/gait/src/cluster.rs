//! Clustering of window operators (thesis Algorithm 2, steps 3-4): features standardized per
//! column, Euclidean distances from one Gram matrix (a single matrix product instead of S²/2
//! vector differences), and HDBSCAN on the precomputed distance matrix, so the number of
//! modes is found, not given.

use dyad_kit::Error;
use nalgebra::DMatrix;

/// HDBSCAN settings, with the meanings of the Python `hdbscan` package.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClusterParams {
    /// Smallest group of windows that counts as a cluster (>= 2).
    pub min_cluster_size: usize,
    /// Neighbours (the point itself included) behind each core distance; `None` means equal
    /// to `min_cluster_size`, as in the Python package.
    pub min_samples: Option<usize>,
    /// Whether the whole set may come back as one cluster.
    pub allow_single_cluster: bool,
}

/// Standardizes each feature column to zero mean and unit variance (constant columns become
/// 0), so that every operator entry weighs the same in the distance.
pub fn standardize_columns(f: &mut DMatrix<f64>) {
    let rows = f.nrows().max(1) as f64;
    for mut col in f.column_iter_mut() {
        let mean = col.sum() / rows;
        let var = col.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / rows;
        let sd = var.sqrt();
        let inv = if sd > 1e-12 { 1.0 / sd } else { 0.0 };
        for v in col.iter_mut() {
            *v = (*v - mean) * inv;
        }
    }
}

/// Pairwise Euclidean distances between the rows of `f`, from the Gram matrix F F^T:
/// d_ij² = g_ii + g_jj - 2 g_ij (clamped at 0 against rounding). Only the upper triangle of
/// the Gram matrix is computed (it is symmetric: half the work of a full product), on
/// row-major copies of the rows so each dot product reads two contiguous slices. Distances
/// are kept as f32: HDBSCAN only compares them, and half the bytes halve the memory
/// traffic of its O(S²) passes.
pub fn distance_matrix(f: &DMatrix<f64>) -> Vec<Vec<f32>> {
    let (s, p) = (f.nrows(), f.ncols());
    let rows: Vec<f64> = (0..s)
        .flat_map(|i| f.row(i).iter().copied().collect::<Vec<_>>())
        .collect();
    let row = |i: usize| &rows[i * p..(i + 1) * p];
    let norms: Vec<f64> = (0..s).map(|i| dot(row(i), row(i))).collect();
    let mut d = vec![vec![0.0f32; s]; s];
    // 64 x 64 tiles of the upper triangle: the mirrored writes d[j][i] then touch 64 rows
    // at a time instead of striding through all S of them for every i.
    const TILE: usize = 64;
    for i0 in (0..s).step_by(TILE) {
        for j0 in (i0..s).step_by(TILE) {
            for i in i0..(i0 + TILE).min(s) {
                let ri = row(i);
                for j in j0.max(i + 1)..(j0 + TILE).min(s) {
                    let v = (norms[i] + norms[j] - 2.0 * dot(ri, row(j)))
                        .max(0.0)
                        .sqrt() as f32;
                    d[i][j] = v;
                    d[j][i] = v;
                }
            }
        }
    }
    d
}

/// Dot product with four independent accumulators (lets the compiler vectorize it).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    acc[0] + acc[1] + acc[2] + acc[3] + tail
}

/// HDBSCAN labels (0.. for clusters, -1 for noise) of the points whose distances are `d`.
pub fn hdbscan_precomputed(d: &[Vec<f32>], params: &ClusterParams) -> Result<Vec<i32>, Error> {
    if params.min_cluster_size < 2 {
        return Err(Error::invalid(
            "min_cluster_size",
            params.min_cluster_size,
            "must be at least 2",
        ));
    }
    let min_samples = params.min_samples.unwrap_or(params.min_cluster_size);
    if min_samples < 1 {
        return Err(Error::invalid(
            "min_samples",
            min_samples,
            "must be at least 1",
        ));
    }
    if d.len() <= min_samples || d.len() < params.min_cluster_size {
        return Err(Error::invalid(
            "min_cluster_size",
            params.min_cluster_size,
            &format!(
                "there are only {} windows to cluster; lower it or use more data",
                d.len()
            ),
        ));
    }
    let hp = hdbscan::HdbscanHyperParams::builder()
        .min_cluster_size(params.min_cluster_size)
        .min_samples(min_samples)
        .allow_single_cluster(params.allow_single_cluster)
        .dist_metric(hdbscan::DistanceMetric::Precalculated)
        .build();
    hdbscan::Hdbscan::new(d, hp)
        .cluster()
        .map_err(|e| Error::internal(format!("hdbscan: {e}")))
}

/// Renumbers cluster labels by first appearance (noise stays -1), so mode 0 is the first
/// mode seen in time and labels do not depend on the clusterer's internal order.
pub fn relabel_by_first_appearance(labels: &[i32]) -> (Vec<i32>, usize) {
    let mut map: Vec<(i32, i32)> = Vec::new();
    let out = labels
        .iter()
        .map(|&l| {
            if l < 0 {
                return -1;
            }
            if let Some(&(_, m)) = map.iter().find(|(k, _)| *k == l) {
                m
            } else {
                let m = map.len() as i32;
                map.push((l, m));
                m
            }
        })
        .collect();
    (out, map.len())
}

/// Adjusted Rand index of two labelings (noise, -1, counts as one more label), for comparing
/// against the Python package.
pub fn adjusted_rand_index(a: &[i32], b: &[i32]) -> f64 {
    use std::collections::HashMap;
    let n = a.len();
    let mut pairs: HashMap<(i32, i32), u64> = HashMap::new();
    let mut ra: HashMap<i32, u64> = HashMap::new();
    let mut rb: HashMap<i32, u64> = HashMap::new();
    for (&x, &y) in a.iter().zip(b) {
        *pairs.entry((x, y)).or_default() += 1;
        *ra.entry(x).or_default() += 1;
        *rb.entry(y).or_default() += 1;
    }
    let c2 = |v: u64| (v * v.saturating_sub(1)) as f64 / 2.0;
    let index: f64 = pairs.values().map(|&v| c2(v)).sum();
    let sa: f64 = ra.values().map(|&v| c2(v)).sum();
    let sb: f64 = rb.values().map(|&v| c2(v)).sum();
    let total = c2(n as u64);
    let expected = if total > 0.0 { sa * sb / total } else { 0.0 };
    let max = (sa + sb) / 2.0;
    if (max - expected).abs() < 1e-12 {
        return 1.0;
    }
    (index - expected) / (max - expected)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distances_from_the_gram_matrix() {
        let f = DMatrix::from_row_slice(3, 2, &[0.0, 0.0, 3.0, 4.0, 1.0, 0.0]);
        let d = distance_matrix(&f);
        assert!((d[0][1] - 5.0).abs() < 1e-6);
        assert!((d[1][2] - 20f32.sqrt()).abs() < 1e-6);
        assert_eq!(d[2][2], 0.0);
    }

    #[test]
    fn ari_and_relabel() {
        assert!((adjusted_rand_index(&[0, 0, 1, 1], &[1, 1, 0, 0]) - 1.0).abs() < 1e-12);
        assert!(adjusted_rand_index(&[0, 0, 1, 1], &[0, 1, 0, 1]) < 0.0);
        assert_eq!(
            relabel_by_first_appearance(&[3, 3, -1, 1, 3]),
            (vec![0, 0, -1, 1, 0], 2)
        );
    }

    #[test]
    fn refuses_too_few_windows() {
        let d = vec![vec![0.0f32; 3]; 3];
        let p = ClusterParams {
            min_cluster_size: 5,
            min_samples: None,
            allow_single_cluster: false,
        };
        let e = hdbscan_precomputed(&d, &p).unwrap_err();
        assert!(e.to_string().contains("only 3 windows"), "{e}");
    }
}
