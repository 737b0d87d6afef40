//! The one name table of each shared enum, as people and files spell them: lowercase words
//! joined by hyphens ("ball-in-bowl", "able-bodied", "paretic"). The CLI's flags, trial
//! `config_json`, statistics levels and the demo's table all use these. Records stores the
//! proto names (`TASK_BALL_IN_BOWL`, from prost's `as_str_name`), which are a wire format,
//! not a display name.

use crate::common::v1::{ArmRole, BallMotion, Group, Side, Task};

/// Name of an unspecified or unknown value (an `i32` that is no variant).
pub const UNSPECIFIED: &str = "unspecified";

/// The display name of a shared enum value, and the value of a display name.
pub trait Named: Sized + Copy + TryFrom<i32> + 'static {
    /// Every specified variant with its name (the unspecified 0 value is left out).
    const NAMES: &'static [(Self, &'static str)];

    /// The display name; [`UNSPECIFIED`] for the 0 value.
    fn name(self) -> &'static str
    where
        Self: PartialEq,
    {
        Self::NAMES
            .iter()
            .find(|(v, _)| *v == self)
            .map_or(UNSPECIFIED, |(_, n)| n)
    }

    /// The variant with this display name.
    fn from_name(name: &str) -> Option<Self> {
        Self::NAMES
            .iter()
            .find(|(_, n)| *n == name)
            .map(|(v, _)| *v)
    }

    /// The display name of a raw proto value; [`UNSPECIFIED`] when it is no variant.
    fn name_of(v: i32) -> &'static str
    where
        Self: PartialEq,
    {
        Self::try_from(v).map_or(UNSPECIFIED, Self::name)
    }
}

impl Named for Task {
    const NAMES: &'static [(Self, &'static str)] = &[
        (Task::BallInBowl, "ball-in-bowl"),
        (Task::NailAndHammer, "nail-and-hammer"),
        (Task::ObjectHit, "object-hit"),
        (Task::OpenLoop, "open-loop"),
    ];
}

impl Named for Side {
    const NAMES: &'static [(Self, &'static str)] = &[(Side::Left, "left"), (Side::Right, "right")];
}

impl Named for ArmRole {
    const NAMES: &'static [(Self, &'static str)] = &[
        (ArmRole::Unaffected, "unaffected"),
        (ArmRole::Nonparetic, "nonparetic"),
        (ArmRole::Paretic, "paretic"),
    ];
}

impl Named for BallMotion {
    const NAMES: &'static [(Self, &'static str)] =
        &[(BallMotion::Moving, "moving"), (BallMotion::Still, "still")];
}

impl Named for Group {
    const NAMES: &'static [(Self, &'static str)] = &[
        (Group::AbleBodied, "able-bodied"),
        (Group::Stroke, "stroke"),
    ];
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trips<E: Named + PartialEq + std::fmt::Debug>() {
        for (v, n) in E::NAMES {
            assert_eq!(v.name(), *n);
            assert_eq!(E::from_name(n), Some(*v));
        }
        assert_eq!(E::from_name("nonsense"), None);
        assert_eq!(E::name_of(0), UNSPECIFIED);
        assert_eq!(E::name_of(999), UNSPECIFIED);
    }

    #[test]
    fn every_table_round_trips() {
        round_trips::<Task>();
        round_trips::<Side>();
        round_trips::<ArmRole>();
        round_trips::<BallMotion>();
        round_trips::<Group>();
        assert_eq!(Task::BallInBowl.name(), "ball-in-bowl");
        assert_eq!(Group::name_of(Group::AbleBodied as i32), "able-bodied");
    }
}
