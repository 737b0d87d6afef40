//! Nonparametric clustering of dynamics (thesis Algorithm 2): windows → per-window EDMD
//! operators → standardized operator features → HDBSCAN → sample labels → linear SVM on the
//! lifted state → per-mode Koopman operators from pooled statistics. The fitted [`Model`]
//! classifies one sample at a time with no allocation ([`Classifier`]).

use dyad_kit::Error;
use nalgebra::DMatrix;

use crate::basis::{Basis, Scaler};
use crate::cluster::{self, ClusterParams, Selection};
use crate::edmd::{self, PairStats};
use crate::svm::{LinearSvm, SvmParams};
use crate::windows::Windows;

/// Most samples a fit accepts (10 minutes at 500 Hz): the distance matrix grows with the
/// square of the window count.
pub const MAX_SAMPLES: usize = 300_000;
/// Most windows a fit clusters (the distance matrix is windows² doubles: 8000² is 512 MB).
pub const MAX_WINDOWS: usize = 8_000;
/// Most channels a series may have.
pub const MAX_CHANNELS: usize = 64;

/// A uniformly sampled multichannel series, channels by samples.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Sampling rate in Hz.
    pub rate_hz: f64,
    /// Channel names (unique), one per channel.
    pub names: Vec<String>,
    /// One vector per channel, all of the same length.
    pub channels: Vec<Vec<f64>>,
}

impl Series {
    /// Number of samples (0 without channels).
    pub fn len(&self) -> usize {
        self.channels.first().map_or(0, Vec::len)
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Refuses a series the pipeline cannot use, naming the field and value.
    pub fn validate(&self) -> Result<(), Error> {
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0) {
            return Err(Error::invalid(
                "sample_rate_hz",
                self.rate_hz,
                "must be finite and > 0",
            ));
        }
        if self.channels.is_empty() {
            return Err(Error::invalid(
                "channels",
                0,
                "at least one channel is needed",
            ));
        }
        if self.channels.len() > MAX_CHANNELS {
            return Err(Error::invalid(
                "channels",
                self.channels.len(),
                &format!("at most {MAX_CHANNELS} channels"),
            ));
        }
        if self.names.len() != self.channels.len() {
            return Err(Error::invalid(
                "channels",
                self.names.len(),
                &format!(
                    "{} names for {} channels",
                    self.names.len(),
                    self.channels.len()
                ),
            ));
        }
        let n = self.len();
        for (name, c) in self.names.iter().zip(&self.channels) {
            if c.len() != n {
                return Err(Error::invalid(
                    &format!("channels[{name}].values"),
                    format!("{} samples", c.len()),
                    &format!("every channel must have {n} samples, as the first one does"),
                ));
            }
            if let Some(i) = c.iter().position(|v| !v.is_finite()) {
                return Err(Error::invalid(
                    &format!("channels[{name}].values[{i}]"),
                    c[i],
                    "every value must be finite (no NaN or infinity)",
                ));
            }
        }
        for (i, a) in self.names.iter().enumerate() {
            if self.names[..i].contains(a) {
                return Err(Error::invalid(
                    "channels.name",
                    format!("{a:?}"),
                    "names must be unique",
                ));
            }
        }
        if n > MAX_SAMPLES {
            return Err(Error::invalid(
                "samples",
                n,
                &format!("at most {MAX_SAMPLES} samples per fit"),
            ));
        }
        Ok(())
    }
}

/// The settings of one NCD fit. `None` fields take defaults from the sample rate and the
/// basis size ([`NcdConfig::resolve`]).
#[derive(Debug, Clone, PartialEq)]
pub struct NcdConfig {
    /// Basis functions of the lifted state.
    pub basis: Basis,
    /// Samples per window; default: 0.12 s of data, at least N + 2 samples.
    pub window: Option<usize>,
    /// Fraction of a window shared with the next, in [0, 1).
    pub overlap: f64,
    /// Ridge λ on the normalized G of each window (thesis eq. 6.2).
    pub regularization: f64,
    /// HDBSCAN's smallest cluster, in windows; default from the window count.
    pub min_cluster_size: Option<usize>,
    /// HDBSCAN's min_samples; `None` means equal to min_cluster_size.
    pub min_samples: Option<usize>,
    /// Whether HDBSCAN may return a single cluster.
    pub allow_single_cluster: bool,
    /// HDBSCAN's cluster selection (excess of mass or leaf).
    pub cluster_selection: Selection,
    /// Label filter: a mode must last this many samples to count (1 = no filter); default
    /// 20 ms.
    pub min_dwell: Option<usize>,
    /// The SVM's penalty C.
    pub svm_c: f64,
    /// Mirror symmetry of the two legs (thesis section 6.4.2: states and basis functions
    /// chosen symmetrically for right and left). Channels whose names differ only in a side
    /// marker (`_l`/`_r`, `_left`/`_right`, or the same as a prefix) share one input scaling,
    /// and each window-operator entry is standardized together with its mirror image, so
    /// that swapping the legs' channels only permutes the features: every distance between
    /// windows, and so the clustering, is the same for the data and their mirror image.
    /// No number of phases per side is imposed. A channel with a side marker but no
    /// partner is refused.
    pub symmetric: bool,
    /// Cluster every window together with its mirror image (its operator with the legs'
    /// channels swapped: its features permuted by [`mirror_features`]). The point set
    /// HDBSCAN sees is then closed under the mirror, so each pattern of one leg is as dense
    /// as its image on the other and the condensed tree is mirror-symmetric; only the data's
    /// own windows label samples. Implies `symmetric`. The default `min_cluster_size` is
    /// 1 % of the clustered windows (twice the data's); `min_samples` is as set.
    pub mirror_windows: bool,
}

impl Default for NcdConfig {
    fn default() -> Self {
        NcdConfig {
            basis: Basis::LINEAR,
            window: None,
            overlap: 0.9,
            regularization: 1e-3,
            min_cluster_size: None,
            min_samples: None,
            allow_single_cluster: false,
            cluster_selection: Selection::ExcessOfMass,
            min_dwell: None,
            svm_c: 1.0,
            symmetric: false,
            mirror_windows: false,
        }
    }
}

/// Settings with every default filled in, as used by a fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Resolved {
    /// Window length and step.
    pub windows: Windows,
    /// HDBSCAN parameters.
    pub cluster: ClusterParams,
    /// Minimum dwell in samples (>= 1).
    pub min_dwell: usize,
}

impl NcdConfig {
    /// Fills the defaults for `n` samples of `channels` channels at `rate_hz`, and refuses
    /// settings that cannot work (a window with fewer samples than basis functions, ...).
    pub fn resolve(&self, n: usize, channels: usize, rate_hz: f64) -> Result<Resolved, Error> {
        let nb = self.basis.len(channels);
        let window = match self.window {
            Some(w) => w,
            // 0.12 s: short against a ~1.1 s stride, so a window rarely spans two phases;
            // never fewer than N + 2 samples (N + 1 pairs for N unknowns per row of K), so
            // 15 at 100 Hz on the linear basis of 12 channels. examples/defaults_study: with
            // 0.15 s the linear basis at 500 Hz found 11/27 of a hemiparetic gait's paretic
            // heel strikes, with 0.12 s all of them, normal gait unchanged.
            None => ((0.12 * rate_hz).round() as usize).max(nb + 2),
        };
        if window <= nb {
            return Err(Error::invalid(
                "window",
                window,
                &format!(
                    "a window needs more samples than the {nb} basis functions of basis {} on {channels} channels",
                    self.basis.name()
                ),
            ));
        }
        if window > n {
            return Err(Error::invalid(
                "window",
                window,
                &format!("longer than the series ({n} samples)"),
            ));
        }
        if !(self.regularization.is_finite() && self.regularization >= 0.0) {
            return Err(Error::invalid(
                "regularization",
                self.regularization,
                "must be finite and >= 0",
            ));
        }
        if !(self.svm_c.is_finite() && self.svm_c > 0.0) {
            return Err(Error::invalid(
                "svm_c",
                self.svm_c,
                "must be finite and > 0",
            ));
        }
        let windows = Windows::new(window, self.overlap)?;
        let count = windows.bounds(n).len();
        if count > MAX_WINDOWS {
            return Err(Error::invalid(
                "overlap",
                self.overlap,
                &format!(
                    "gives {count} windows; at most {MAX_WINDOWS} (lower the overlap or use a longer window)"
                ),
            ));
        }
        let min_cluster_size = match self.min_cluster_size {
            Some(m) => m,
            // A phase recurs once per stride: a cluster holds about (windows per stride) ×
            // (phase fraction) × strides windows. 1 % of the windows, at least 5, keeps
            // phases of a tenth of the cycle over ~10 strides and rejects one-off transients.
            None => (count * (1 + usize::from(self.mirror_windows)) / 100).max(5),
        };
        let min_dwell = match self.min_dwell {
            Some(0) => return Err(Error::invalid("min_dwell", 0, "must be at least 1 sample")),
            Some(d) => d,
            None => ((0.02 * rate_hz).round() as usize).max(1),
        };
        Ok(Resolved {
            windows,
            cluster: ClusterParams {
                min_cluster_size,
                min_samples: self.min_samples,
                allow_single_cluster: self.allow_single_cluster,
                selection: self.cluster_selection,
            },
            min_dwell,
        })
    }
}

/// A fitted segmentation model: everything needed to classify new samples.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// Channel names, in the order samples must come.
    pub channel_names: Vec<String>,
    /// Sampling rate of the training data (Hz).
    pub rate_hz: f64,
    /// Basis of the lifted state.
    pub basis: Basis,
    /// Input scaling.
    pub scaler: Scaler,
    /// Indicator function on Ψ(x) without its constant term.
    pub svm: LinearSvm,
    /// Label filter (samples).
    pub min_dwell: usize,
    /// One Koopman operator per mode (N x N), from the pooled pairs of that mode.
    pub mode_operators: Vec<DMatrix<f64>>,
}

/// What a fit returns besides the model.
#[derive(Debug, Clone, PartialEq)]
pub struct Fit {
    /// The model.
    pub model: Model,
    /// The settings used.
    pub resolved: Resolved,
    /// Mode of each sample: the classifier's output with the dwell filter.
    pub modes: Vec<usize>,
    /// Cluster label of each window (-1 noise), in window order.
    pub window_labels: Vec<i32>,
    /// Bounds of each window.
    pub window_bounds: Vec<(usize, usize)>,
    /// Number of modes found.
    pub mode_count: usize,
}

/// A change of mode at `index` (the first sample of the new mode).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Transition {
    /// Sample index where the new mode starts.
    pub index: usize,
    /// Mode before.
    pub from: usize,
    /// Mode after.
    pub to: usize,
}

/// Every mode change in `modes`.
pub fn transitions(modes: &[usize]) -> Vec<Transition> {
    modes
        .windows(2)
        .enumerate()
        .filter(|(_, w)| w[0] != w[1])
        .map(|(i, w)| Transition {
            index: i + 1,
            from: w[0],
            to: w[1],
        })
        .collect()
}

/// Offline dwell filter. A run of at least `min_dwell` samples lasts, and so do the first and
/// the last run whatever their length: a run cut off by the start or the end of the recording
/// is truncated by the data, and the part of it that is seen does not show it to be short
/// (a mode that begins 14 ms before the end of a recording is not a 14 ms blip). The shorter
/// runs between two lasting runs are flicker. Flicker
/// between two lasting runs of the same mode takes that mode; flicker between lasting runs of
/// modes `a` and `b` is split at its midpoint, the first half to `a` and the rest to `b`, so
/// the transition falls at the centre of the ambiguous stretch rather than at its end (giving
/// the whole stretch to the old mode delayed every transition by half the flicker). The
/// streaming [`Classifier`] dates its confirmed transitions the same way, and
/// [`Classifier::finish`] gives the transition into a run the end of the stream cut short.
pub fn dwell_filter(modes: &mut [usize], min_dwell: usize) {
    if min_dwell <= 1 || modes.is_empty() {
        return;
    }
    // (start, end, mode) of every lasting run, in order.
    let mut lasting: Vec<(usize, usize, usize)> = Vec::new();
    let mut i = 0;
    while i < modes.len() {
        let mut j = i;
        while j < modes.len() && modes[j] == modes[i] {
            j += 1;
        }
        if j - i >= min_dwell || i == 0 || j == modes.len() {
            lasting.push((i, j, modes[i]));
        }
        i = j;
    }
    for pair in lasting.windows(2) {
        let ((_, end, a), (start, _, b)) = (pair[0], pair[1]);
        let mid = if a == b {
            start
        } else {
            flicker_midpoint(end, start)
        };
        modes[end..mid].fill(a);
        modes[mid..start].fill(b);
    }
}

/// Where a transition falls when the old mode last lasted until `end` (exclusive) and the
/// new one lasts from `start`: the midpoint of the flicker between them.
fn flicker_midpoint(end: usize, start: usize) -> usize {
    end + (start - end) / 2
}

/// The other leg's name of a channel name with a side marker (`knee_angle_l` →
/// `knee_angle_r`, `left_hip` → `right_hip`), `None` without one.
fn other_side(name: &str) -> Option<String> {
    const SUFFIXES: [(&str, &str); 4] = [
        ("_l", "_r"),
        ("_r", "_l"),
        ("_left", "_right"),
        ("_right", "_left"),
    ];
    const PREFIXES: [(&str, &str); 4] = [
        ("l_", "r_"),
        ("r_", "l_"),
        ("left_", "right_"),
        ("right_", "left_"),
    ];
    let lower = name.to_ascii_lowercase();
    for (a, b) in SUFFIXES {
        if let Some(stem) = lower.strip_suffix(a) {
            return Some(format!("{stem}{b}"));
        }
    }
    for (a, b) in PREFIXES {
        if let Some(stem) = lower.strip_prefix(a) {
            return Some(format!("{b}{stem}"));
        }
    }
    None
}

/// The mirror image of each channel under swapping the legs: `partner[i]` is the channel
/// whose name is channel `i`'s with the other side marker, `i` itself for a channel with no
/// side marker. Refused when a channel with a marker has no partner or no channel has one.
pub fn mirror_channels(names: &[String]) -> Result<Vec<usize>, Error> {
    let lower: Vec<String> = names.iter().map(|n| n.to_ascii_lowercase()).collect();
    let mut partner = Vec::with_capacity(names.len());
    for (i, name) in names.iter().enumerate() {
        match other_side(name) {
            None => partner.push(i),
            Some(other) => match lower.iter().position(|n| *n == other) {
                Some(j) => partner.push(j),
                None => {
                    return Err(Error::invalid(
                        "symmetric",
                        format!("{name:?}"),
                        &format!("channel {name:?} has no mirror channel {other:?}"),
                    ));
                }
            },
        }
    }
    if partner.iter().enumerate().all(|(i, &p)| i == p) {
        return Err(Error::invalid(
            "symmetric",
            "true",
            "no left/right channel pairs (names ending in _l/_r or _left/_right)",
        ));
    }
    Ok(partner)
}

/// The mirror image of each window-operator feature (entry (r, c) of K, r ≥ 1, flattened as
/// [`edmd::operator_features`]) under the channel permutation `channel_partner`: every block
/// of the basis (linear, quadratic, ...) holds one function per channel in channel order, so
/// function 1 + b·C + i maps to 1 + b·C + partner[i] and the constant to itself.
pub fn mirror_features(channel_partner: &[usize], basis: Basis) -> Vec<usize> {
    let c = channel_partner.len();
    let nb = basis.len(c);
    let f = |j: usize| {
        if j == 0 {
            0
        } else {
            1 + (j - 1) / c * c + channel_partner[(j - 1) % c]
        }
    };
    (1..nb)
        .flat_map(|r| (0..nb).map(move |col| (f(r) - 1) * nb + f(col)))
        .collect()
}

/// What clustering needs from a series: its scaling, its lifted state and the standardized
/// operator features of its windows (steps 1-4 of Algorithm 2 up to the distances).
struct Lifted {
    scaler: Scaler,
    psi: DMatrix<f64>,
    features: DMatrix<f64>,
    bounds: Vec<(usize, usize)>,
    /// The mirror image of each feature column, when the fit is symmetric.
    feature_partner: Option<Vec<usize>>,
}

/// The rows of `f` followed by their mirror images (row r with column j taken from column
/// `partner[j]`): a point set closed under the mirror.
pub fn with_mirror_images(f: &DMatrix<f64>, partner: &[usize]) -> DMatrix<f64> {
    let n = f.nrows();
    DMatrix::from_fn(2 * n, f.ncols(), |r, j| {
        if r < n {
            f[(r, j)]
        } else {
            f[(r - n, partner[j])]
        }
    })
}

fn lift_and_window(
    series: &Series,
    config: &NcdConfig,
    resolved: &Resolved,
) -> Result<Lifted, Error> {
    let partner = if config.symmetric || config.mirror_windows {
        Some(mirror_channels(&series.names)?)
    } else {
        None
    };
    let scaler = Scaler::fit_paired(&series.channels, partner.as_deref());
    let psi = lifted(series, &scaler, config.basis);
    let bounds = resolved.windows.bounds(series.len());
    let mut features = window_features(&psi, &bounds, config.regularization)?;
    let feature_partner = partner.map(|p| mirror_features(&p, config.basis));
    cluster::standardize_column_pairs(&mut features, feature_partner.as_deref());
    Ok(Lifted {
        scaler,
        psi,
        features,
        bounds,
        feature_partner,
    })
}

/// The lifted, scaled series: samples by basis functions.
fn lifted(series: &Series, scaler: &Scaler, basis: Basis) -> DMatrix<f64> {
    let c = series.channels.len();
    let nb = basis.len(c);
    let n = series.len();
    let mut psi = DMatrix::zeros(n, nb);
    let mut x = vec![0.0; c];
    let mut row = vec![0.0; nb];
    for i in 0..n {
        for (xc, ch) in x.iter_mut().zip(&series.channels) {
            *xc = ch[i];
        }
        scaler.apply(&mut x);
        basis.lift_into(&x, &mut row);
        for (j, v) in row.iter().enumerate() {
            psi[(i, j)] = *v;
        }
    }
    psi
}

/// Steps 1-3 of Algorithm 2: one EDMD operator per window of the lifted series `psi`
/// (samples by basis functions), flattened without its constant row into one feature row
/// per window.
pub fn window_features(
    psi: &DMatrix<f64>,
    bounds: &[(usize, usize)],
    regularization: f64,
) -> Result<DMatrix<f64>, Error> {
    let nb = psi.ncols();
    let per = (nb - 1) * nb;
    let mut features = DMatrix::zeros(bounds.len(), per);
    let mut row = Vec::with_capacity(per);
    for (w, &(start, end)) in bounds.iter().enumerate() {
        let k = PairStats::of_run(psi, start, end - start)
            .operator(regularization)
            .ok_or_else(|| {
                Error::invalid(
                    "regularization",
                    regularization,
                    &format!(
                        "window {w} (samples {start}..{end}) has a singular G; use a ridge > 0"
                    ),
                )
            })?;
        row.clear();
        edmd::operator_features(&k, &mut row);
        for (j, v) in row.iter().enumerate() {
            features[(w, j)] = *v;
        }
    }
    Ok(features)
}

/// Standardized window-operator features (one row per window) and the window bounds.
pub type WindowFeatures = (DMatrix<f64>, Vec<(usize, usize)>);

/// The standardized window-operator features of `series` under `config` (what a fit
/// clusters), with the window bounds.
pub fn clustering_features(series: &Series, config: &NcdConfig) -> Result<WindowFeatures, Error> {
    series.validate()?;
    let resolved = config.resolve(series.len(), series.channels.len(), series.rate_hz)?;
    let l = lift_and_window(series, config, &resolved)?;
    Ok((l.features, l.bounds))
}

/// Fits NCD to `series`.
pub fn fit(series: &Series, config: &NcdConfig) -> Result<Fit, Error> {
    series.validate()?;
    let n = series.len();
    let c = series.channels.len();
    let resolved = config.resolve(n, c, series.rate_hz)?;
    let Lifted {
        scaler,
        psi,
        features,
        bounds,
        feature_partner,
    } = lift_and_window(series, config, &resolved)?;
    // Step 4: cluster the operators (standardized above), with their mirror images if asked.
    let features = match (&feature_partner, config.mirror_windows) {
        (Some(p), true) => with_mirror_images(&features, p),
        _ => features,
    };
    let d = cluster::distance_matrix(&features);
    drop(features);
    let mut raw = cluster::hdbscan_precomputed(&d, &resolved.cluster)?;
    drop(d);
    raw.truncate(bounds.len());
    let (window_labels, mode_count) = cluster::relabel_by_first_appearance(&raw);
    if mode_count == 0 {
        return Err(Error::FailedPrecondition(format!(
            "no recurring mode found among {} windows (all noise); lower min_cluster_size (now {}) or give more data",
            bounds.len(),
            resolved.cluster.min_cluster_size
        )));
    }
    // Step 5: label samples by their nearest window; tail and noise are left to the SVM.
    let nearest = resolved.windows.nearest_window(n);
    let mut train_x = Vec::new();
    let mut train_y = Vec::new();
    for (i, w) in nearest.iter().enumerate() {
        if let Some(w) = w {
            let l = window_labels[*w];
            if l >= 0 {
                train_x.push(psi.row(i).iter().skip(1).copied().collect::<Vec<f64>>());
                train_y.push(l as usize);
            }
        }
    }
    // Step 6: the indicator function.
    let svm = LinearSvm::train(
        &train_x,
        &train_y,
        mode_count,
        &SvmParams {
            c: config.svm_c,
            ..SvmParams::default()
        },
    );
    drop(train_x);
    let mut modes: Vec<usize> = (0..n)
        .map(|i| {
            let r: Vec<f64> = psi.row(i).iter().skip(1).copied().collect();
            svm.predict(&r)
        })
        .collect();
    dwell_filter(&mut modes, resolved.min_dwell);
    // Per-mode Koopman operators from the pooled pairs whose both samples are in the mode.
    let mode_operators = pooled_operators(&psi, &modes, mode_count, config.regularization);
    Ok(Fit {
        model: Model {
            channel_names: series.names.clone(),
            rate_hz: series.rate_hz,
            basis: config.basis,
            scaler,
            svm,
            min_dwell: resolved.min_dwell,
            mode_operators,
        },
        resolved,
        modes,
        window_labels,
        window_bounds: bounds,
        mode_count,
    })
}

/// One operator per mode from every run of consecutive samples in that mode (a mode that
/// never lasts two samples gets the zero operator).
fn pooled_operators(
    psi: &DMatrix<f64>,
    modes: &[usize],
    count: usize,
    lambda: f64,
) -> Vec<DMatrix<f64>> {
    let nb = psi.ncols();
    let mut stats: Vec<PairStats> = (0..count).map(|_| PairStats::zeros(nb)).collect();
    let mut i = 0;
    while i < modes.len() {
        let mut j = i;
        while j < modes.len() && modes[j] == modes[i] {
            j += 1;
        }
        if let Some(s) = stats.get_mut(modes[i]) {
            s.add(&PairStats::of_run(psi, i, j - i));
        }
        i = j;
    }
    stats
        .iter()
        .map(|s| {
            s.operator(lambda.max(1e-12))
                .unwrap_or_else(|| DMatrix::zeros(nb, nb))
        })
        .collect()
}

impl Model {
    /// Number of modes.
    pub fn modes(&self) -> usize {
        self.svm.classes()
    }

    /// A streaming classifier with its own scratch space and dwell state.
    pub fn classifier(&self) -> Classifier<'_> {
        let c = self.channel_names.len();
        Classifier {
            model: self,
            x: vec![0.0; c],
            psi: vec![0.0; self.basis.len(c)],
            current: None,
            candidate: 0,
            run: 0,
            settled_end: 0,
            index: 0,
        }
    }

    /// Modes of a whole series with the offline dwell filter (as a fit labels its data).
    pub fn classify_series(&self, series: &Series) -> Result<Vec<usize>, Error> {
        series.validate()?;
        self.check_channels(series.channels.len())?;
        let mut cl = self.classifier();
        let mut modes: Vec<usize> = (0..series.len())
            .map(|i| {
                for (x, ch) in cl.x.iter_mut().zip(&series.channels) {
                    *x = ch[i];
                }
                cl.raw_mode_of_buffer()
            })
            .collect();
        dwell_filter(&mut modes, self.min_dwell);
        Ok(modes)
    }

    /// Refuses a sample width other than the model's channel count.
    pub fn check_channels(&self, got: usize) -> Result<(), Error> {
        if got != self.channel_names.len() {
            return Err(Error::invalid(
                "channels",
                got,
                &format!(
                    "the model was fitted on {} channels ({})",
                    self.channel_names.len(),
                    self.channel_names.join(", ")
                ),
            ));
        }
        Ok(())
    }
}

/// What the streaming classifier says about one sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Step {
    /// Index of this sample in the stream.
    pub index: u64,
    /// The mode in force after this sample (dwell-filtered).
    pub mode: usize,
    /// The classifier's raw answer for this sample alone.
    pub raw_mode: usize,
    /// A confirmed transition, dated as the offline [`dwell_filter`] dates it: midway between
    /// the end of the old mode's last lasting run and the start of the new mode's run (the
    /// new mode's first sample when there was no flicker).
    pub transition: Option<Transition>,
}

/// Classifies one sample at a time (causal dwell filter: a new mode is confirmed after it has
/// lasted `min_dwell` samples, and its transition is dated to the midpoint of the flicker
/// before it, as offline).
#[derive(Debug, Clone)]
pub struct Classifier<'m> {
    model: &'m Model,
    x: Vec<f64>,
    psi: Vec<f64>,
    current: Option<usize>,
    candidate: usize,
    run: usize,
    /// One past the last sample of the current mode's last lasting run.
    settled_end: u64,
    index: u64,
}

impl Classifier<'_> {
    fn raw_mode_of_buffer(&mut self) -> usize {
        self.model.scaler.apply(&mut self.x);
        self.model.basis.lift_into(&self.x, &mut self.psi);
        self.model.svm.predict(&self.psi[1..])
    }

    /// Classifies one sample (`x` in the model's channel order, raw units).
    pub fn push(&mut self, x: &[f64]) -> Result<Step, Error> {
        self.model.check_channels(x.len())?;
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid(
                &format!("values[{i}]"),
                x[i],
                "must be finite",
            ));
        }
        self.x.copy_from_slice(x);
        let raw = self.raw_mode_of_buffer();
        let index = self.index;
        self.index += 1;
        let mut transition = None;
        match self.current {
            None => {
                // The first run lasts whatever its length (as offline).
                self.current = Some(raw);
                self.candidate = raw;
                self.run = 1;
                self.settled_end = index + 1;
            }
            Some(cur) => {
                let first_run = self.run as u64 == index && raw == self.candidate;
                if raw == self.candidate {
                    self.run += 1;
                } else {
                    self.candidate = raw;
                    self.run = 1;
                }
                if self.candidate == cur && (first_run || self.run >= self.model.min_dwell) {
                    self.settled_end = index + 1;
                } else if self.candidate != cur && self.run >= self.model.min_dwell {
                    let start = index + 1 - self.run as u64;
                    let at = flicker_midpoint(self.settled_end as usize, start as usize);
                    transition = Some(Transition {
                        index: at,
                        from: cur,
                        to: self.candidate,
                    });
                    self.current = Some(self.candidate);
                    self.settled_end = index + 1;
                }
            }
        }
        Ok(Step {
            index,
            mode: self.current.unwrap_or(raw),
            raw_mode: raw,
            transition,
        })
    }

    /// At the end of a stream: the transition into the run the end cut short, if that run's
    /// mode differs from the mode in force (a run shorter than `min_dwell` that was still
    /// unconfirmed), dated as the offline [`dwell_filter`] dates it, since a run cut off by
    /// the end of the data lasts there. `None` when the last run is the mode in force or was
    /// confirmed already. Pushing more samples afterwards continues the stream as before.
    pub fn finish(&self) -> Option<Transition> {
        let cur = self.current?;
        (self.candidate != cur).then(|| {
            let start = (self.index - self.run as u64) as usize;
            Transition {
                index: flicker_midpoint(self.settled_end as usize, start),
                from: cur,
                to: self.candidate,
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dwell_filter_merges_short_runs() {
        let mut m = vec![0, 0, 0, 1, 0, 0, 2, 2, 2, 2, 1, 1, 1, 0, 1, 1, 1];
        dwell_filter(&mut m, 3);
        // The flicker 3..6 between the lasting runs of 0 (0..3) and 2 (6..10) is split at
        // its midpoint 4; the short run of 0 at 13 between two lasting runs of 1 is theirs.
        assert_eq!(m, vec![0, 0, 0, 0, 2, 2, 2, 2, 2, 2, 1, 1, 1, 1, 1, 1, 1]);
        let t = transitions(&m);
        assert_eq!(
            t,
            vec![
                Transition {
                    index: 4,
                    from: 0,
                    to: 2
                },
                Transition {
                    index: 10,
                    from: 2,
                    to: 1
                }
            ]
        );
        // Flicker between two lasting runs of one mode is that mode; a short first run is
        // kept.
        let mut m = vec![1, 0, 0, 0, 1, 0, 0, 0];
        dwell_filter(&mut m, 3);
        assert_eq!(m, vec![1, 0, 0, 0, 0, 0, 0, 0]);
    }

    #[test]
    fn a_mode_cut_off_by_the_end_of_the_recording_is_kept() {
        // 200 samples of mode 0, then mode 1 from sample 195: 5 samples before the end,
        // shorter than the dwell of 10. The end of the data cuts the run, so it lasts, and
        // the transition is at 195 (the old filter gave the run to mode 0 and lost it).
        let n = 200;
        let mut m: Vec<usize> = (0..n).map(|i| usize::from(i >= 195)).collect();
        dwell_filter(&mut m, 10);
        assert_eq!(
            transitions(&m),
            vec![Transition {
                index: 195,
                from: 0,
                to: 1
            }]
        );
        // With flicker before it (raw 1 at 190 and 192), the transition is dated at the
        // midpoint of the flicker, 190 + (194 - 190) / 2 = 192, as between two lasting runs.
        let mut m: Vec<usize> = (0..n).map(|i| usize::from(i >= 194)).collect();
        m[190] = 1;
        m[192] = 1;
        dwell_filter(&mut m, 10);
        assert_eq!(
            transitions(&m),
            vec![Transition {
                index: 192,
                from: 0,
                to: 1
            }]
        );
        // Flicker back into the mode in force at the end is that mode: no transition.
        let mut m = vec![0; n];
        m[196] = 1;
        m[198] = 1;
        dwell_filter(&mut m, 10);
        assert!(m.iter().all(|&v| v == 0));
        // A short run in the middle (not touching either end) is still flicker.
        let mut m = vec![0; n];
        m[100..105].fill(1);
        dwell_filter(&mut m, 10);
        assert!(m.iter().all(|&v| v == 0));
        // The streaming classifier reports the same transition when the stream ends.
        let model = integer_model(2, 10);
        let mut cl = model.classifier();
        let mut online = Vec::new();
        for i in 0..n {
            online.extend(
                cl.push(&[f64::from(u8::from(i >= 195))])
                    .unwrap()
                    .transition,
            );
        }
        assert!(online.is_empty(), "5 samples of mode 1 do not confirm it");
        assert_eq!(
            cl.finish(),
            Some(Transition {
                index: 195,
                from: 0,
                to: 1
            })
        );
    }

    #[test]
    fn flicker_around_a_switch_is_split_at_its_centre() {
        // A switch from 0 to 1 at sample 100, read through symmetric flicker: every sample
        // within 8 of the switch has the other mode every other sample. The old filter
        // (short runs to the mode before) dated it at the first lasting run of 1 (107);
        // splitting the flicker at its midpoint dates it at 100.
        let mut m: Vec<usize> = (0..200).map(|i| usize::from(i >= 100)).collect();
        for (i, v) in m.iter_mut().enumerate().take(108).skip(92) {
            if i % 2 == 1 {
                *v = 1 - *v;
            }
        }
        let mut f = m.clone();
        dwell_filter(&mut f, 4);
        assert_eq!(
            transitions(&f),
            vec![Transition {
                index: 100,
                from: 0,
                to: 1
            }]
        );
    }

    /// A one-channel model whose classifier answers the nearest integer class of the value
    /// (scores 2cx - c², the argmax of -(x - c)²).
    fn integer_model(classes: usize, min_dwell: usize) -> Model {
        Model {
            channel_names: vec!["x".into()],
            rate_hz: 100.0,
            basis: Basis::LINEAR,
            scaler: Scaler {
                mean: vec![0.0],
                scale: vec![1.0],
            },
            svm: LinearSvm {
                mean: vec![0.0],
                inv_scale: vec![1.0],
                weights: (0..classes)
                    .map(|c| vec![2.0 * c as f64, -((c * c) as f64)])
                    .collect(),
            },
            min_dwell,
            mode_operators: Vec::new(),
        }
    }

    #[test]
    fn streaming_transitions_match_the_offline_filter() {
        let mut rng = crate::rng::Rng::new(11);
        for trial in 0..40 {
            let dwell = 1 + trial % 6;
            let model = integer_model(3, dwell);
            // Runs of random modes and lengths 1-12, so both flicker and lasting runs occur.
            let mut raw = Vec::new();
            while raw.len() < 400 {
                let mode = rng.below(3);
                let len = 1 + rng.below(12);
                raw.extend(std::iter::repeat_n(mode, len));
            }
            let series = Series {
                rate_hz: 100.0,
                names: vec!["x".into()],
                channels: vec![raw.iter().map(|&m| m as f64).collect()],
            };
            let offline = model.classify_series(&series).unwrap();
            let mut cl = model.classifier();
            let mut online = Vec::new();
            for &m in &raw {
                let step = cl.push(&[m as f64]).unwrap();
                assert_eq!(step.raw_mode, m);
                online.extend(step.transition);
            }
            online.extend(cl.finish());
            assert_eq!(online, transitions(&offline), "dwell {dwell}");
            assert!(dwell == 1 || online.len() < transitions(&raw).len());
        }
    }

    #[test]
    fn pooled_operator_of_one_mode_is_the_system_operator() {
        // x_{k+1} = M x_k in runs split across two labels' worth of runs, all mode 0: the
        // pooled operator over the runs recovers M (the constant row/column as identity).
        let m = [[0.95, 0.1], [-0.1, 0.9]];
        let mut rng = crate::rng::Rng::new(5);
        let mut rows = Vec::new();
        let mut modes = Vec::new();
        for run in 0..10 {
            let mut x = [rng.normal(), rng.normal()];
            for _ in 0..15 {
                rows.push(x);
                // Alternate labels per run so runs are pooled, not concatenated.
                modes.push(run % 2);
                x = [
                    m[0][0] * x[0] + m[0][1] * x[1],
                    m[1][0] * x[0] + m[1][1] * x[1],
                ];
            }
        }
        let psi = DMatrix::from_fn(
            rows.len(),
            3,
            |i, j| if j == 0 { 1.0 } else { rows[i][j - 1] },
        );
        let ops = pooled_operators(&psi, &modes, 2, 0.0);
        for k in &ops {
            for r in 0..2 {
                for c in 0..2 {
                    assert!((k[(r + 1, c + 1)] - m[r][c]).abs() < 1e-6, "{k}");
                }
            }
        }
    }

    #[test]
    fn classifier_refuses_the_wrong_width() {
        let model = Model {
            channel_names: (0..12).map(|i| format!("c{i}")).collect(),
            rate_hz: 500.0,
            basis: Basis::LINEAR,
            scaler: Scaler {
                mean: vec![0.0; 12],
                scale: vec![1.0; 12],
            },
            svm: LinearSvm {
                mean: vec![0.0; 12],
                inv_scale: vec![1.0; 12],
                weights: vec![vec![0.0; 13]],
            },
            min_dwell: 1,
            mode_operators: Vec::new(),
        };
        let e = model.classifier().push(&[0.0; 10]).unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument);
        assert!(
            e.to_string()
                .contains("channels = 10: the model was fitted on 12 channels"),
            "{e}"
        );
        assert!(model.classifier().push(&[f64::NAN; 12]).is_err());
        assert_eq!(model.classifier().push(&[0.0; 12]).unwrap().mode, 0);
    }

    fn series(channels: Vec<Vec<f64>>) -> Series {
        Series {
            rate_hz: 100.0,
            names: (0..channels.len()).map(|i| format!("c{i}")).collect(),
            channels,
        }
    }

    #[test]
    fn bad_series_are_refused() {
        let e = series(vec![vec![1.0; 10], vec![1.0; 9]])
            .validate()
            .unwrap_err();
        assert!(
            e.to_string().contains("channels[c1].values = 9 samples"),
            "{e}"
        );
        let e = series(vec![vec![1.0, f64::NAN]]).validate().unwrap_err();
        assert!(
            e.to_string().contains("channels[c0].values[1] = NaN"),
            "{e}"
        );
        let cfg = NcdConfig {
            basis: Basis::parse("quadratic").unwrap(),
            window: Some(20),
            ..NcdConfig::default()
        };
        // 12 channels, quadratic: 25 basis functions > 20 samples per window.
        let e = cfg.resolve(1000, 12, 500.0).unwrap_err();
        assert!(e.to_string().contains("window = 20"), "{e}");
        assert!(e.to_string().contains("25 basis functions"), "{e}");
    }

    #[test]
    fn mirror_channels_pair_the_legs_and_refuse_an_unpaired_side() {
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let p = mirror_channels(&names(&[
            "knee_l",
            "trunk",
            "KNEE_R",
            "left_hip",
            "right_hip",
        ]))
        .unwrap();
        assert_eq!(p, vec![2, 1, 0, 4, 3]);
        let e = mirror_channels(&names(&["knee_l", "hip_r"])).unwrap_err();
        assert!(
            e.to_string().contains("\"knee_l\" has no mirror channel"),
            "{e}"
        );
        let e = mirror_channels(&names(&["a", "b"])).unwrap_err();
        assert!(e.to_string().contains("no left/right channel pairs"), "{e}");
        // Quadratic basis on 2 channels swapped: functions [1, x0, x1, x0², x1²] map to
        // [1, x1, x0, x1², x0²]; entry (r, c) of K to (f(r), f(c)).
        let m = mirror_features(&[1, 0], Basis::parse("quadratic").unwrap());
        assert_eq!(m.len(), 4 * 5);
        assert_eq!(m[0], 5); // K[1][0] -> K[2][0]
        assert_eq!(m[1], 7); // K[1][1] -> K[2][2]
        assert_eq!(m[3 * 5 + 4], 2 * 5 + 3); // K[4][4] -> K[3][3]
        assert!((0..m.len()).all(|j| m[m[j]] == j));
    }

    /// Swapping the legs' channels permutes the features by `mirror_features` (with or
    /// without `symmetric`: every scaling is per channel and per column); with `symmetric` a
    /// channel and its mirror share one scaling, and each feature column and its mirror one
    /// standardization, so the scaling commutes with the mirror itself (what mirrored windows
    /// rely on); without it they differ.
    #[test]
    fn symmetric_features_are_mirror_equivariant() {
        let w = crate::walking::generate(&crate::walking::WalkingParams {
            rate_hz: 100.0,
            duration_s: 6.0,
            ..crate::walking::WalkingParams::default()
        })
        .unwrap();
        let partner = mirror_channels(&w.series.names).unwrap();
        let mirrored = Series {
            rate_hz: w.series.rate_hz,
            names: w.series.names.clone(),
            channels: partner
                .iter()
                .map(|&p| w.series.channels[p].clone())
                .collect(),
        };
        for symmetric in [true, false] {
            let cfg = NcdConfig {
                basis: Basis::parse("quadratic").unwrap(),
                window: Some(30),
                regularization: 0.5,
                symmetric,
                ..NcdConfig::default()
            };
            let (f, bounds) = clustering_features(&w.series, &cfg).unwrap();
            let (g, bounds_m) = clustering_features(&mirrored, &cfg).unwrap();
            assert_eq!(bounds, bounds_m);
            let m = mirror_features(&partner, cfg.basis);
            let worst = (0..f.nrows())
                .flat_map(|r| (0..f.ncols()).map(move |j| (r, j)))
                .map(|(r, j)| (g[(r, j)] - f[(r, m[j])]).abs())
                .fold(0.0, f64::max);
            assert!(worst < 1e-9, "{worst}");
            let s = Scaler::fit_paired(&w.series.channels, symmetric.then_some(&partner[..]));
            let alike = partner
                .iter()
                .enumerate()
                .all(|(i, &p)| s.mean[i] == s.mean[p] && s.scale[i] == s.scale[p]);
            assert_eq!(alike, symmetric);
        }
        // Pooled standardization of a column pair, by hand: values 1, 3 | 5, 5 pool to mean
        // 3.5 and variance (6.25 + 0.25 + 2.25 + 2.25) / 4; the third column alone.
        let sd = 2.75f64.sqrt();
        let mut x = DMatrix::from_row_slice(2, 3, &[1.0, 5.0, 2.0, 3.0, 5.0, 6.0]);
        cluster::standardize_column_pairs(&mut x, Some(&[1, 0, 2]));
        let want =
            DMatrix::from_row_slice(2, 3, &[-2.5 / sd, 1.5 / sd, -1.0, -0.5 / sd, 1.5 / sd, 1.0]);
        assert!((x - want).abs().max() < 1e-12);
        let bad = Series {
            names: (0..12).map(|i| format!("c{i}")).collect(),
            ..w.series.clone()
        };
        let cfg = NcdConfig {
            symmetric: true,
            ..NcdConfig::default()
        };
        let e = fit(&bad, &cfg).unwrap_err();
        assert!(e.to_string().contains("symmetric"), "{e}");
    }

    #[test]
    fn mirror_images_close_the_point_set() {
        let f = DMatrix::from_row_slice(2, 3, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let g = with_mirror_images(&f, &[2, 1, 0]);
        assert_eq!(
            g,
            DMatrix::from_row_slice(
                4,
                3,
                &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 3.0, 2.0, 1.0, 6.0, 5.0, 4.0]
            )
        );
        // A fit with mirrored windows labels the data's own windows only, and its default
        // min_cluster_size counts the clustered windows.
        let w = crate::walking::generate(&crate::walking::WalkingParams {
            rate_hz: 100.0,
            duration_s: 20.0,
            ..crate::walking::WalkingParams::default()
        })
        .unwrap();
        let cfg = NcdConfig {
            overlap: 0.8,
            mirror_windows: true,
            ..NcdConfig::default()
        };
        let fit = fit(&w.series, &cfg).unwrap();
        let plain = cfg.resolve(w.series.len(), 12, 100.0).unwrap();
        assert_eq!(fit.window_labels.len(), fit.window_bounds.len());
        assert_eq!(
            plain.cluster.min_cluster_size,
            (2 * fit.window_bounds.len() / 100).max(5)
        );
        assert_eq!(fit.modes.len(), w.series.len());
    }
}
