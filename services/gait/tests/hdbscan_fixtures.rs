//! HDBSCAN on precomputed distances agrees with the Python `hdbscan` package
//! (fixtures from scripts/reference/gait_hdbscan.py), with excess-of-mass and leaf selection.

use dyad_gait::cluster::{self, ClusterParams};
use nalgebra::DMatrix;

fn check(name: &str) {
    let path = format!(
        "{}/tests/fixtures/hdbscan_{name}.json",
        env!("CARGO_MANIFEST_DIR")
    );
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let points: Vec<Vec<f64>> = serde_json::from_value(doc["points"].clone()).unwrap();
    let want: Vec<i32> = serde_json::from_value(doc["labels"].clone()).unwrap();
    let dim = points[0].len();
    let f = DMatrix::from_fn(points.len(), dim, |i, j| points[i][j]);
    let d = cluster::distance_matrix(&f);
    let params = ClusterParams {
        min_cluster_size: doc["min_cluster_size"].as_u64().unwrap() as usize,
        min_samples: doc["min_samples"].as_u64().map(|v| v as usize),
        allow_single_cluster: false,
        selection: cluster::Selection::parse(
            doc["cluster_selection_method"].as_str().unwrap_or("eom"),
        )
        .unwrap(),
    };
    let got = cluster::hdbscan_precomputed(&d, &params).unwrap();
    let ari = cluster::adjusted_rand_index(&got, &want);
    let clusters = |l: &[i32]| {
        l.iter()
            .filter(|&&v| v >= 0)
            .collect::<std::collections::BTreeSet<_>>()
            .len()
    };
    println!(
        "{name}: ARI {ari:.4}, clusters {} vs {}",
        clusters(&got),
        clusters(&want)
    );
    assert!(ari >= 0.99, "{name}: ARI {ari}");
}

#[test]
fn density_fixture() {
    check("density");
}

#[test]
fn five_clusters_fixture() {
    check("five");
}

#[test]
fn elongated_fixture() {
    check("elongated");
}

#[test]
fn nested_fixture_excess_of_mass() {
    check("nested_eom");
}

#[test]
fn nested_fixture_leaf() {
    check("nested_leaf");
}

#[test]
fn density_fixture_leaf() {
    check("density_leaf");
}
