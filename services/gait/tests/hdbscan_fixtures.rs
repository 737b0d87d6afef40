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
    // Asking for exactly the number of clusters excess of mass found returns excess of
    // mass's clusters (it is the most stable cover of the condensed tree), and asking for
    // more than the tree has leaves is refused by name.
    if params.selection == cluster::Selection::ExcessOfMass {
        let k = clusters(&got);
        let counted = cluster::hdbscan_precomputed(
            &d,
            &ClusterParams {
                selection: cluster::Selection::Count(k),
                ..params
            },
        )
        .unwrap();
        assert_eq!(cluster::adjusted_rand_index(&counted, &got), 1.0, "{name}");
        let e = cluster::hdbscan_precomputed(
            &d,
            &ClusterParams {
                selection: cluster::Selection::Count(points.len()),
                ..params
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("at most"), "{e}");
    }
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

/// `count:N` against an exhaustive search over the package's condensed tree
/// (scripts/reference/gait_hdbscan_count.py): for every N the package's tree can be cut into,
/// the same clusters; N = 1 (the root, not allowed) refused.
#[test]
fn count_selection_matches_an_exhaustive_search_on_the_packages_tree() {
    let dir = format!("{}/tests/fixtures", env!("CARGO_MANIFEST_DIR"));
    let read = |f: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(format!("{dir}/{f}")).unwrap()).unwrap()
    };
    let doc = read("hdbscan_count.json");
    let src = read(doc["points_from"].as_str().unwrap());
    let points: Vec<Vec<f64>> = serde_json::from_value(src["points"].clone()).unwrap();
    let f = DMatrix::from_fn(points.len(), points[0].len(), |i, j| points[i][j]);
    let d = cluster::distance_matrix(&f);
    let params = |k: usize| ClusterParams {
        min_cluster_size: doc["min_cluster_size"].as_u64().unwrap() as usize,
        min_samples: doc["min_samples"].as_u64().map(|v| v as usize),
        allow_single_cluster: false,
        selection: cluster::Selection::Count(k),
    };
    let by_count = doc["labels_by_count"].as_object().unwrap();
    assert!(by_count.len() >= 4, "{:?}", by_count.keys());
    for (k, want) in by_count {
        let want: Vec<i32> = serde_json::from_value(want.clone()).unwrap();
        let k: usize = k.parse().unwrap();
        let got = cluster::hdbscan_precomputed(&d, &params(k)).unwrap();
        let ari = cluster::adjusted_rand_index(&got, &want);
        assert!(ari >= 0.99, "count {k}: ARI {ari}");
        let found = got
            .iter()
            .filter(|&&l| l >= 0)
            .collect::<std::collections::BTreeSet<_>>();
        assert_eq!(found.len(), k, "count {k}");
    }
    let e = cluster::hdbscan_precomputed(&d, &params(1)).unwrap_err();
    assert!(e.to_string().contains("exactly 1 clusters"), "{e}");
}
