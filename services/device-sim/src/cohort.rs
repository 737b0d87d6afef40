//! A simulated study population like the thesis's (SPEC §1): 7 able-bodied participants
//! (thesis ch. 2) and 13 chronic stroke survivors with the UE-FMA scores and stroke sides of
//! thesis Table 3.1 (4 mild, UE-FMA > 45; 9 moderate-severe, <= 45).

use serde::Serialize;

use dyad_proto::study::MAX_UE_FMA;

use crate::domain::{Group, Side};

/// UE-FMA of the 13 stroke survivors of thesis Table 3.1, in the table's order.
pub const TABLE_3_1_UE_FMA: [u32; 13] = [51, 49, 31, 30, 52, 58, 17, 13, 32, 26, 7, 9, 21];
/// Their stroke (paretic) side, in the same order.
pub const TABLE_3_1_PARETIC_SIDE: [Side; 13] = [
    Side::Left,
    Side::Right,
    Side::Right,
    Side::Left,
    Side::Right,
    Side::Right,
    Side::Left,
    Side::Right,
    Side::Left,
    Side::Right,
    Side::Right,
    Side::Right,
    Side::Left,
];
/// Able-bodied participants of the validation study (thesis ch. 2: n = 7).
pub const ABLE_BODIED_COUNT: usize = 7;
/// Above this UE-FMA a stroke is mild (thesis §3.4: "mild impairment (UE-FMA > 45)").
pub const MILD_ABOVE_UE_FMA: u32 = 45;

/// One simulated person.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Member {
    /// Pseudonymous code: AB1..AB7, S1..S13.
    pub code: String,
    pub group: Group,
    /// UE-FMA 0-66 (66 for able-bodied people, who are not scored).
    pub ue_fma: u32,
    /// The paretic side of a stroke survivor.
    pub paretic_side: Option<Side>,
    /// Seed of the person's traits (`PersonTraits::drawn`).
    pub person_seed: u64,
}

impl Member {
    /// Whether this is a moderate-severe stroke survivor (UE-FMA <= 45).
    pub fn moderate_severe(&self) -> bool {
        self.group == Group::Stroke && self.ue_fma <= MILD_ABOVE_UE_FMA
    }

    /// Whether this is a mild stroke survivor (UE-FMA > 45).
    pub fn mild(&self) -> bool {
        self.group == Group::Stroke && self.ue_fma > MILD_ABOVE_UE_FMA
    }
}

/// The 20 people of the thesis's two studies; person seeds derived from `seed`.
pub fn thesis_cohort(seed: u64) -> Vec<Member> {
    let mut out = Vec::with_capacity(ABLE_BODIED_COUNT + TABLE_3_1_UE_FMA.len());
    for i in 0..ABLE_BODIED_COUNT {
        out.push(Member {
            code: format!("AB{}", i + 1),
            group: Group::AbleBodied,
            ue_fma: MAX_UE_FMA,
            paretic_side: None,
            person_seed: dyad_kit::rng::derive_seed(seed, i as u64),
        });
    }
    for (i, (fma, side)) in TABLE_3_1_UE_FMA
        .iter()
        .zip(TABLE_3_1_PARETIC_SIDE)
        .enumerate()
    {
        out.push(Member {
            code: format!("S{}", i + 1),
            group: Group::Stroke,
            ue_fma: *fma,
            paretic_side: Some(side),
            person_seed: dyad_kit::rng::derive_seed(seed, 100 + i as u64),
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cohort_has_the_thesis_spread() {
        let c = thesis_cohort(1);
        assert_eq!(c.len(), 20);
        assert_eq!(c.iter().filter(|m| m.group == Group::AbleBodied).count(), 7);
        assert_eq!(c.iter().filter(|m| m.mild()).count(), 4);
        assert_eq!(c.iter().filter(|m| m.moderate_severe()).count(), 9);
        let mut seeds: Vec<u64> = c.iter().map(|m| m.person_seed).collect();
        seeds.sort_unstable();
        seeds.dedup();
        assert_eq!(seeds.len(), 20, "every person is someone else");
        assert_eq!(thesis_cohort(1), c, "deterministic");
        assert_ne!(thesis_cohort(2)[0].person_seed, c[0].person_seed);
    }
}
