//! What both diagnoses' verdicts say of a model: how far above the noise floor its held-out
//! error stays, and what share of the nominal model's gap above the floor it removes.

/// A model's held-out error against the nominal model's and the noise floor (in the
/// diagnosis's own units: NRMSE for the balancing robot, the position's unit for a drive).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Remaining {
    pub(crate) nominal: f64,
    pub(crate) after: f64,
    pub(crate) floor: f64,
}

impl Remaining {
    /// The share of the nominal model's gap above the noise floor the model removes (the
    /// gap taken as no less than 1e-300, so a nominal model at the floor gives a share of
    /// the right sign, not a NaN).
    pub(crate) fn removed(&self) -> f64 {
        (self.nominal - self.after) / (self.nominal - self.floor).max(1e-300)
    }

    /// The nominal model's gap above the noise floor.
    pub(crate) fn nominal_excess(&self) -> f64 {
        self.nominal - self.floor
    }

    /// What stays above the noise floor.
    pub(crate) fn excess(&self) -> f64 {
        self.after - self.floor
    }
}

/// The accepted effects' names for a verdict: "none" when there are none.
pub(crate) fn effect_list<'a>(names: impl IntoIterator<Item = &'a str>) -> String {
    let names: Vec<&str> = names.into_iter().collect();
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_share_removed_is_of_the_gap_above_the_floor() {
        let r = Remaining {
            nominal: 5.0,
            after: 2.0,
            floor: 1.0,
        };
        assert_eq!(r.removed(), 0.75);
        assert_eq!(r.excess(), 1.0);
        // A nominal model at the floor: a share of the right sign, not a NaN.
        let at = Remaining {
            nominal: 1.0,
            after: 1.5,
            floor: 1.0,
        };
        assert!(at.removed() < 0.0 && at.removed().is_finite());
        assert_eq!(effect_list([]), "none");
        assert_eq!(effect_list(["a", "b"]), "a, b");
    }
}
