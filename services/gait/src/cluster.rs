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
    /// How clusters are chosen from the condensed tree.
    pub selection: Selection,
}

/// HDBSCAN's cluster selection method (`cluster_selection_method` of the Python package).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Selection {
    /// Excess of mass: the most stable clusters (the package's default).
    #[default]
    ExcessOfMass,
    /// The leaves of the condensed tree: many small, homogeneous clusters.
    Leaf,
    /// Exactly this many clusters: of the ways to cover the condensed tree with that many
    /// clusters (every leaf under exactly one of them, as excess of mass covers it), the one
    /// with the largest total stability. With the count excess of mass finds, it returns
    /// excess of mass's clusters; with another count it is excess of mass constrained to
    /// "decompose into N phases". Text form `count:N`.
    Count(usize),
}

impl Selection {
    /// Parses `eom`, `leaf` or `count:N` (N >= 1).
    pub fn parse(name: &str) -> Result<Selection, Error> {
        let lower = name.trim().to_ascii_lowercase();
        match lower.as_str() {
            "" | "eom" | "excess_of_mass" => Ok(Selection::ExcessOfMass),
            "leaf" => Ok(Selection::Leaf),
            other => match other.strip_prefix("count:").map(str::parse::<usize>) {
                Some(Ok(k)) if k >= 1 => Ok(Selection::Count(k)),
                _ => Err(Error::invalid(
                    "cluster_selection",
                    format!("{name:?}"),
                    "expected eom, leaf or count:N with N >= 1",
                )),
            },
        }
    }

    /// The name `parse` reads back.
    pub fn name(&self) -> String {
        match self {
            Selection::ExcessOfMass => "eom".to_string(),
            Selection::Leaf => "leaf".to_string(),
            Selection::Count(k) => format!("count:{k}"),
        }
    }
}

/// Standardizes each feature column to zero mean and unit variance (constant columns become
/// 0), so that every operator entry weighs the same in the distance.
pub fn standardize_columns(f: &mut DMatrix<f64>) {
    standardize_column_pairs(f, None);
}

/// As [`standardize_columns`], but column `j` and column `partner[j]` share one mean and one
/// standard deviation, those of their values pooled (`partner` is an involution: a column
/// that is its own partner is standardized alone). With `partner` the mirror image of each
/// operator entry under swapping the legs' channels, swapping them permutes the standardized
/// columns exactly, so every distance between windows is unchanged.
pub fn standardize_column_pairs(f: &mut DMatrix<f64>, partner: Option<&[usize]>) {
    let rows = f.nrows().max(1) as f64;
    for j in 0..f.ncols() {
        let p = partner.map_or(j, |m| m[j]);
        if p < j {
            continue; // done with its partner
        }
        let cols: &[usize] = if p == j { &[j] } else { &[j, p] };
        let n = rows * cols.len() as f64;
        let mean = cols.iter().map(|&c| f.column(c).sum()).sum::<f64>() / n;
        let var = cols
            .iter()
            .flat_map(|&c| {
                f.column(c)
                    .iter()
                    .map(|v| (v - mean) * (v - mean))
                    .collect::<Vec<_>>()
            })
            .sum::<f64>()
            / n;
        let sd = var.sqrt();
        let inv = if sd > 1e-12 { 1.0 / sd } else { 0.0 };
        for &c in cols {
            for v in f.column_mut(c).iter_mut() {
                *v = (*v - mean) * inv;
            }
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

/// HDBSCAN labels (0.. for clusters, -1 for noise) of the points whose distances are `d`
/// (a symmetric matrix with a zero diagonal), with the algorithm and the meanings of the
/// Python `hdbscan` package (Campello, Moulavi and Sander 2013; McInnes and Healy 2017):
///
/// 1. core distance of each point: the distance to its `min_samples`-th nearest other
///    point, by partial selection of its row;
/// 2. a minimum spanning tree of the mutual-reachability graph
///    (max(core_i, core_j, d_ij)) by Prim's algorithm in O(n²), never storing the graph;
/// 3. the single-linkage tree from the tree's edges in order of weight (union-find);
/// 4. the condensed tree: splits into two parts of at least `min_cluster_size` points are
///    clusters, smaller parts are points falling out of their cluster at λ = 1/distance;
/// 5. cluster selection by excess of mass (or the leaves), from the clusters' stabilities;
/// 6. each point takes the selected cluster it belongs to, or noise.
///
/// Written here because the `hdbscan` crate took 0.6 s of a 1.4 s fit on 2133 windows;
/// this takes milliseconds on the same matrix.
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
    let n = d.len();
    if let Some(i) = d.iter().position(|r| r.len() != n) {
        return Err(Error::internal(format!(
            "distance matrix row {i} has {} entries, not {n}",
            d[i].len()
        )));
    }
    let core = core_distances(d, min_samples);
    let mst = prim_mst(d, &core);
    let linkage = single_linkage(n, mst);
    let condensed = condense(n, &linkage, params.min_cluster_size);
    label_points(n, &condensed, params)
}

/// The distance from each point to its `k`-th nearest other point (the point itself is at
/// rank 0 with distance 0, as in the Python package).
fn core_distances(d: &[Vec<f32>], k: usize) -> Vec<f32> {
    let mut scratch = Vec::with_capacity(d.len());
    d.iter()
        .map(|row| {
            scratch.clear();
            scratch.extend_from_slice(row);
            let (_, v, _) = scratch.select_nth_unstable_by(k, |a, b| a.total_cmp(b));
            *v
        })
        .collect()
}

/// Prim's algorithm on the mutual-reachability graph: n-1 edges (a, b, weight), starting
/// from point 0, each row of `d` read once.
fn prim_mst(d: &[Vec<f32>], core: &[f32]) -> Vec<(usize, usize, f32)> {
    let n = d.len();
    let mut in_tree = vec![false; n];
    let mut best = vec![f32::INFINITY; n];
    let mut from = vec![0usize; n];
    let mut edges = Vec::with_capacity(n.saturating_sub(1));
    let mut current = 0;
    in_tree[0] = true;
    for _ in 1..n {
        let row = &d[current];
        let cc = core[current];
        let mut next = usize::MAX;
        let mut next_w = f32::INFINITY;
        for j in 0..n {
            if in_tree[j] {
                continue;
            }
            let w = row[j].max(cc).max(core[j]);
            if w < best[j] {
                best[j] = w;
                from[j] = current;
            }
            if best[j] < next_w || next == usize::MAX {
                next_w = best[j];
                next = j;
            }
        }
        in_tree[next] = true;
        edges.push((from[next], next, next_w));
        current = next;
    }
    edges
}

/// One merge of the single-linkage tree: nodes `a` and `b` (points are 0..n, merges n..)
/// join at `distance` into a node of `size` points.
#[derive(Debug, Clone, Copy)]
struct Merge {
    a: usize,
    b: usize,
    distance: f32,
    size: usize,
}

fn single_linkage(n: usize, mut mst: Vec<(usize, usize, f32)>) -> Vec<Merge> {
    mst.sort_by(|x, y| x.2.total_cmp(&y.2));
    // Union-find over points and merge nodes; `node` maps a set's root to its tree node.
    let mut parent: Vec<usize> = (0..n).collect();
    let mut node: Vec<usize> = (0..n).collect();
    let mut size = vec![1usize; n];
    fn find(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    let mut merges = Vec::with_capacity(mst.len());
    for (a, b, w) in mst {
        let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
        let merged = size[ra] + size[rb];
        merges.push(Merge {
            a: node[ra],
            b: node[rb],
            distance: w,
            size: merged,
        });
        let (big, small) = if size[ra] >= size[rb] {
            (ra, rb)
        } else {
            (rb, ra)
        };
        parent[small] = big;
        size[big] = merged;
        node[big] = n + merges.len() - 1;
    }
    merges
}

/// A row of the condensed tree: `child` (a point < n, or a cluster >= n) leaves `parent`
/// (a cluster) at `lambda` = 1/distance.
#[derive(Debug, Clone, Copy)]
struct Condensed {
    parent: usize,
    child: usize,
    lambda: f64,
    size: usize,
}

fn condense(n: usize, merges: &[Merge], min_cluster_size: usize) -> Vec<Condensed> {
    let size_of = |x: usize| if x < n { 1 } else { merges[x - n].size };
    let root = n + merges.len() - 1;
    let mut relabel = vec![0usize; root + 1];
    relabel[root] = n;
    let mut next_label = n + 1;
    let mut out = Vec::with_capacity(2 * n);
    // Breadth first from the root, as the Python package does (cluster labels in order).
    let mut queue = std::collections::VecDeque::from([root]);
    let mut leaves = Vec::new();
    let points_under = |x: usize, out: &mut Vec<usize>| {
        out.clear();
        let mut stack = vec![x];
        while let Some(v) = stack.pop() {
            if v < n {
                out.push(v);
            } else {
                stack.push(merges[v - n].a);
                stack.push(merges[v - n].b);
            }
        }
    };
    while let Some(v) = queue.pop_front() {
        if v < n {
            continue;
        }
        let m = merges[v - n];
        let lambda = if m.distance > 0.0 {
            1.0 / f64::from(m.distance)
        } else {
            f64::INFINITY
        };
        let (lc, rc) = (size_of(m.a), size_of(m.b));
        let here = relabel[v];
        let big = |c: usize| c >= min_cluster_size;
        match (big(lc), big(rc)) {
            (true, true) => {
                for (child, count) in [(m.a, lc), (m.b, rc)] {
                    relabel[child] = next_label;
                    out.push(Condensed {
                        parent: here,
                        child: next_label,
                        lambda,
                        size: count,
                    });
                    next_label += 1;
                    queue.push_back(child);
                }
            }
            (false, false) => {
                for child in [m.a, m.b] {
                    points_under(child, &mut leaves);
                    for &p in &leaves {
                        out.push(Condensed {
                            parent: here,
                            child: p,
                            lambda,
                            size: 1,
                        });
                    }
                }
            }
            (false, true) | (true, false) => {
                let (small, kept) = if lc < min_cluster_size {
                    (m.a, m.b)
                } else {
                    (m.b, m.a)
                };
                relabel[kept] = here;
                points_under(small, &mut leaves);
                for &p in &leaves {
                    out.push(Condensed {
                        parent: here,
                        child: p,
                        lambda,
                        size: 1,
                    });
                }
                queue.push_back(kept);
            }
        }
    }
    out
}

/// Stability of each cluster, cluster selection and point labels.
fn label_points(n: usize, tree: &[Condensed], params: &ClusterParams) -> Result<Vec<i32>, Error> {
    let clusters = tree
        .iter()
        .map(|r| r.child + 1)
        .max()
        .unwrap_or(n + 1)
        .max(n + 1)
        - n;
    // Birth λ of each cluster (the root's is 0) and its stability Σ (λ_child − λ_birth)·size.
    let mut birth = vec![0.0f64; clusters];
    let mut cluster_parent = vec![usize::MAX; clusters];
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); clusters];
    for r in tree.iter().filter(|r| r.child >= n) {
        birth[r.child - n] = r.lambda;
        cluster_parent[r.child - n] = r.parent - n;
        children[r.parent - n].push(r.child - n);
    }
    let mut stability = vec![0.0f64; clusters];
    for r in tree {
        let c = r.parent - n;
        let l = if r.lambda.is_finite() {
            r.lambda
        } else {
            // A zero distance: every finite λ of the tree is below it; use the largest.
            tree.iter()
                .map(|t| t.lambda)
                .filter(|l| l.is_finite())
                .fold(0.0, f64::max)
        };
        stability[c] += (l - birth[c]) * r.size as f64;
    }
    let mut selected = vec![false; clusters];
    let first = usize::from(!params.allow_single_cluster);
    match params.selection {
        Selection::ExcessOfMass => {
            // Bottom-up (children have larger labels than their parents).
            for c in (first..clusters).rev() {
                let sub: f64 = children[c].iter().map(|&k| stability[k]).sum();
                if sub > stability[c] {
                    selected[c] = false;
                    stability[c] = sub;
                } else {
                    selected[c] = true;
                    // Deselect every descendant.
                    let mut stack = children[c].clone();
                    while let Some(k) = stack.pop() {
                        selected[k] = false;
                        stack.extend_from_slice(&children[k]);
                    }
                }
            }
        }
        Selection::Leaf => {
            for c in first..clusters {
                selected[c] = children[c].is_empty();
            }
            if !selected.iter().any(|s| *s) && params.allow_single_cluster {
                selected[0] = true;
            }
        }
        Selection::Count(k) => {
            selected = best_cover(&stability, &children, k, params.allow_single_cluster)
                .ok_or_else(|| {
                    // The finest cover is the leaves (the root only if it may be one).
                    let most = (first..clusters).filter(|&c| children[c].is_empty()).count();
                    Error::invalid(
                        "cluster_selection",
                        format!("\"count:{k}\""),
                        &format!(
                            "the condensed tree at min_cluster_size {} cannot be cut into exactly {k} clusters (at most {most}); lower min_cluster_size or ask for another count",
                            params.min_cluster_size
                        ),
                    )
                })?;
        }
    }
    // Label map in cluster order; each point takes its nearest selected ancestor.
    let mut label = vec![-1i32; clusters];
    let mut next = 0;
    for c in 0..clusters {
        if selected[c] {
            label[c] = next;
            next += 1;
        }
    }
    // The nearest selected ancestor of each cluster (itself included).
    let mut owner = vec![-1i32; clusters];
    for c in 0..clusters {
        owner[c] = if selected[c] {
            label[c]
        } else if cluster_parent[c] != usize::MAX {
            owner[cluster_parent[c]]
        } else {
            -1
        };
    }
    let max_root_lambda = tree
        .iter()
        .filter(|r| r.parent == n)
        .map(|r| r.lambda)
        .fold(f64::NEG_INFINITY, f64::max);
    let mut out = vec![-1i32; n];
    for r in tree.iter().filter(|r| r.child < n) {
        let c = r.parent - n;
        out[r.child] = if c == 0 && selected[0] {
            // The root as the single cluster: only the points that stay to its densest level.
            if r.lambda >= max_root_lambda {
                label[0]
            } else {
                -1
            }
        } else {
            owner[c]
        };
    }
    Ok(out)
}

/// The cover of the condensed tree by exactly `k` clusters with the largest total stability
/// (`None` when no cover has `k` clusters), by dynamic programming from the leaves: for each
/// cluster c and count j, best[c][j] is the largest stability of j clusters at or under c that
/// cover c's leaves; j = 1 is c itself, j >= 2 splits j between c's two children. Children
/// have larger indices than their parents. The root (index 0) is a candidate only when a single cluster is allowed.
fn best_cover(
    stability: &[f64],
    children: &[Vec<usize>],
    k: usize,
    allow_single_cluster: bool,
) -> Option<Vec<bool>> {
    let clusters = stability.len();
    if k == 0 || clusters == 0 {
        return None;
    }
    const NONE: f64 = f64::NEG_INFINITY;
    // best[c][j] for j in 0..=k (j = 0 is never a cover) and, for j >= 2, the count given to
    // the first child.
    let mut best = vec![vec![NONE; k + 1]; clusters];
    let mut split = vec![vec![0usize; k + 1]; clusters];
    for c in (0..clusters).rev() {
        match children[c].as_slice() {
            [a, b] => {
                for j in 2..=k {
                    for ja in 1..j {
                        let v = best[*a][ja] + best[*b][j - ja];
                        if v > best[c][j] {
                            best[c][j] = v;
                            split[c][j] = ja;
                        }
                    }
                }
            }
            [] => {}
            // The condensed tree splits a cluster into two children or not at all.
            _ => return None,
        }
        if c > 0 || allow_single_cluster {
            // One cluster covering c's leaves is c itself (a split needs one per child).
            best[c][1] = stability[c];
        }
    }
    if best[0][k] == NONE {
        return None;
    }
    let mut selected = vec![false; clusters];
    let mut stack = vec![(0usize, k)];
    while let Some((c, j)) = stack.pop() {
        if j == 1 {
            selected[c] = true;
        } else {
            let ja = split[c][j];
            stack.push((children[c][0], ja));
            stack.push((children[c][1], j - ja));
        }
    }
    Some(selected)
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

    /// Every cover of the tree (`children`) under cluster `c`, as lists of clusters.
    fn covers(children: &[Vec<usize>], c: usize, root_allowed: bool) -> Vec<Vec<usize>> {
        let mut out = Vec::new();
        if c > 0 || root_allowed {
            out.push(vec![c]);
        }
        if let [a, b] = children[c].as_slice() {
            for x in covers(children, *a, true) {
                for y in covers(children, *b, true) {
                    out.push([x.clone(), y].concat());
                }
            }
        }
        out
    }

    #[test]
    fn best_cover_is_the_most_stable_cover_of_that_size() {
        // 0 → (1, 2), 1 → (3, 4), 2 → (5, 6), 4 → (7, 8): leaves 3, 5, 6, 7, 8.
        let children = vec![
            vec![1, 2],
            vec![3, 4],
            vec![5, 6],
            vec![],
            vec![7, 8],
            vec![],
            vec![],
            vec![],
            vec![],
        ];
        let mut rng = crate::rng::Rng::new(7);
        for _ in 0..50 {
            let stability: Vec<f64> = (0..9).map(|_| rng.normal().abs() * 10.0).collect();
            for single in [false, true] {
                for k in 1..=6 {
                    let mut all = covers(&children, 0, single);
                    all.iter_mut().for_each(|c| c.sort_unstable());
                    let best = all
                        .iter()
                        .filter(|c| c.len() == k)
                        .map(|c| c.iter().map(|&i| stability[i]).sum::<f64>())
                        .fold(f64::NEG_INFINITY, f64::max);
                    match best_cover(&stability, &children, k, single) {
                        None => assert_eq!(best, f64::NEG_INFINITY, "k {k}"),
                        Some(sel) => {
                            let chosen: Vec<usize> = (0..9).filter(|&i| sel[i]).collect();
                            assert!(all.contains(&chosen), "{chosen:?} is not a cover");
                            assert_eq!(chosen.len(), k);
                            let got: f64 = chosen.iter().map(|&i| stability[i]).sum();
                            assert!((got - best).abs() < 1e-9, "k {k}: {got} vs {best}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn count_selection_parses_and_names() {
        assert_eq!(Selection::parse("count:6").unwrap(), Selection::Count(6));
        assert_eq!(Selection::Count(6).name(), "count:6");
        for bad in ["count:0", "count:", "count:x", "biggest"] {
            let e = Selection::parse(bad).unwrap_err().to_string();
            assert!(e.contains("cluster_selection") && e.contains(bad), "{e}");
        }
    }

    #[test]
    fn refuses_too_few_windows() {
        let d = vec![vec![0.0f32; 3]; 3];
        let p = ClusterParams {
            min_cluster_size: 5,
            min_samples: None,
            allow_single_cluster: false,
            selection: Selection::ExcessOfMass,
        };
        let e = hdbscan_precomputed(&d, &p).unwrap_err();
        assert!(e.to_string().contains("only 3 windows"), "{e}");
    }
}
