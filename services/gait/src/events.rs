//! Gait events and their validation (thesis section 6.4.2): heel strike on the rising edge
//! of thresholded heel pressure, toe-off on the falling edge of thresholded toe pressure,
//! matched against predicted mode transitions within a tolerance.

use serde::Serialize;

use crate::ncd::Transition;

/// Which foot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// Left foot.
    Left,
    /// Right foot.
    Right,
}

/// Which event.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    /// Rising edge of heel pressure.
    HeelStrike,
    /// Falling edge of toe pressure.
    ToeOff,
}

/// One ground-truth event.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Event {
    /// Sample index of the first sample past the edge.
    pub index: usize,
    /// Foot.
    pub side: Side,
    /// Event.
    pub kind: Kind,
}

/// Rising (`rising = true`) or falling edges of `x > threshold`; the first sample is never
/// an edge.
pub fn edges(x: &[f64], threshold: f64, rising: bool) -> Vec<usize> {
    x.windows(2)
        .enumerate()
        .filter(|(_, w)| {
            let (a, b) = (w[0] > threshold, w[1] > threshold);
            if rising { !a && b } else { a && !b }
        })
        .map(|(i, _)| i + 1)
        .collect()
}

/// Heel strikes and toe-offs from left/right heel and toe pressure, sorted by index.
pub fn detect(heel: &[Vec<f64>; 2], toe: &[Vec<f64>; 2], threshold: f64) -> Vec<Event> {
    let mut out = Vec::new();
    for (s, side) in [Side::Left, Side::Right].into_iter().enumerate() {
        for index in edges(&heel[s], threshold, true) {
            out.push(Event {
                index,
                side,
                kind: Kind::HeelStrike,
            });
        }
        for index in edges(&toe[s], threshold, false) {
            out.push(Event {
                index,
                side,
                kind: Kind::ToeOff,
            });
        }
    }
    out.sort_by_key(|e| e.index);
    out
}

/// How one kind of event on one side matched the transitions.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EventMatch {
    /// Foot.
    pub side: Side,
    /// Event.
    pub kind: Kind,
    /// The transition type (from → to) chosen for this event: the one that matches most
    /// events, then with the smallest mean absolute offset. `None` when none matched.
    pub transition: Option<(usize, usize)>,
    /// Ground-truth events of this kind.
    pub events: usize,
    /// Events with a transition of the chosen type within tolerance.
    pub matched: usize,
    /// Signed offsets (prediction - truth) in ms of the matched events.
    pub offsets_ms: Vec<f64>,
}

/// The validation of a segmentation against ground-truth events.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Validation {
    /// Per side and kind.
    pub groups: Vec<EventMatch>,
    /// All events.
    pub events: usize,
    /// All matched events.
    pub matched: usize,
    /// matched / events (0 without events).
    pub classification_rate: f64,
    /// Mean absolute offset of matched events (ms).
    pub mean_abs_offset_ms: f64,
    /// Standard deviation of the absolute offsets (ms).
    pub sd_abs_offset_ms: f64,
    /// Mean signed offset (ms): negative means predictions come early.
    pub mean_offset_ms: f64,
}

/// Matches `events` (only the kinds in `kinds`) against `transitions` within `tolerance`
/// samples, at `rate_hz`.
pub fn validate(
    events: &[Event],
    transitions: &[Transition],
    kinds: &[Kind],
    tolerance: usize,
    rate_hz: f64,
) -> Validation {
    let mut types: Vec<(usize, usize)> = transitions.iter().map(|t| (t.from, t.to)).collect();
    types.sort_unstable();
    types.dedup();
    let mut groups = Vec::new();
    for side in [Side::Left, Side::Right] {
        for &kind in kinds {
            let truth: Vec<usize> = events
                .iter()
                .filter(|e| e.side == side && e.kind == kind)
                .map(|e| e.index)
                .collect();
            let mut best: Option<((usize, usize), Vec<f64>)> = None;
            for &ty in &types {
                let idx: Vec<usize> = transitions
                    .iter()
                    .filter(|t| (t.from, t.to) == ty)
                    .map(|t| t.index)
                    .collect();
                let offsets: Vec<f64> = truth
                    .iter()
                    .filter_map(|&e| {
                        let k = idx.partition_point(|&i| i < e);
                        let cands = [k.checked_sub(1).map(|j| idx[j]), idx.get(k).copied()];
                        cands
                            .into_iter()
                            .flatten()
                            .map(|i| i as i64 - e as i64)
                            .min_by_key(|d| d.abs())
                            .filter(|d| d.unsigned_abs() as usize <= tolerance)
                            .map(|d| d as f64 * 1000.0 / rate_hz)
                    })
                    .collect();
                let better = match &best {
                    None => !offsets.is_empty(),
                    Some((_, b)) => {
                        offsets.len() > b.len()
                            || (offsets.len() == b.len() && mean_abs(&offsets) < mean_abs(b))
                    }
                };
                if better {
                    best = Some((ty, offsets));
                }
            }
            let (transition, offsets_ms) = match best {
                Some((t, o)) => (Some(t), o),
                None => (None, Vec::new()),
            };
            groups.push(EventMatch {
                side,
                kind,
                transition,
                events: truth.len(),
                matched: offsets_ms.len(),
                offsets_ms,
            });
        }
    }
    let all: Vec<f64> = groups
        .iter()
        .flat_map(|g| g.offsets_ms.iter().copied())
        .collect();
    let events_n: usize = groups.iter().map(|g| g.events).sum();
    let abs: Vec<f64> = all.iter().map(|v| v.abs()).collect();
    let m = mean(&abs);
    let sd = if abs.len() > 1 {
        (abs.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (abs.len() - 1) as f64).sqrt()
    } else {
        0.0
    };
    Validation {
        events: events_n,
        matched: all.len(),
        classification_rate: if events_n > 0 {
            all.len() as f64 / events_n as f64
        } else {
            0.0
        },
        mean_abs_offset_ms: m,
        sd_abs_offset_ms: sd,
        mean_offset_ms: mean(&all),
        groups,
    }
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

fn mean_abs(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::INFINITY
    } else {
        v.iter().map(|x| x.abs()).sum::<f64>() / v.len() as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edges_and_matching() {
        let x = [0.0, 1.0, 1.0, 0.0, 0.0, 1.0];
        assert_eq!(edges(&x, 0.5, true), vec![1, 5]);
        assert_eq!(edges(&x, 0.5, false), vec![3]);
        let events = [
            Event {
                index: 100,
                side: Side::Left,
                kind: Kind::HeelStrike,
            },
            Event {
                index: 200,
                side: Side::Left,
                kind: Kind::HeelStrike,
            },
            Event {
                index: 300,
                side: Side::Left,
                kind: Kind::HeelStrike,
            },
        ];
        let tr = [
            Transition {
                index: 103,
                from: 1,
                to: 0,
            },
            Transition {
                index: 150,
                from: 0,
                to: 1,
            },
            Transition {
                index: 198,
                from: 1,
                to: 0,
            },
            Transition {
                index: 250,
                from: 0,
                to: 1,
            },
            Transition {
                index: 340,
                from: 1,
                to: 0,
            },
        ];
        let v = validate(&events, &tr, &[Kind::HeelStrike], 10, 1000.0);
        let left = &v.groups[0];
        assert_eq!(left.transition, Some((1, 0)));
        assert_eq!(left.matched, 2);
        assert_eq!(left.offsets_ms, vec![3.0, -2.0]);
        assert_eq!(v.events, 3);
        assert!((v.classification_rate - 2.0 / 3.0).abs() < 1e-12);
        assert!((v.mean_abs_offset_ms - 2.5).abs() < 1e-12);
    }
}
