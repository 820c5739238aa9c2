//! Registries: concepts with a fixed set of named values (baselines, architectures, ...). Each
//! lists its values once, with the spelling every command line, file and report uses and one
//! line that help texts show; the command line reads its choices from here instead of keeping
//! a copy.

/// A concept whose values are listed once, each with its name and a line about it.
pub trait Named: Copy + PartialEq + Send + Sync + 'static {
    /// Every value, in the order help texts and tables list them.
    const ALL: &'static [Self];

    /// Its spelling (`cv`, `infer-skip`).
    fn name(self) -> &'static str;

    /// One line for help texts.
    fn about(self) -> &'static str;

    /// The value spelled `name`, if one is.
    fn named(name: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|v| v.name() == name)
    }

    /// Every name, comma-separated (for messages).
    fn names() -> String {
        Self::ALL.iter().map(|v| v.name()).collect::<Vec<_>>().join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Clone, Copy, Debug, PartialEq)]
    enum Side {
        Left,
        Right,
    }

    impl Named for Side {
        const ALL: &'static [Self] = &[Side::Left, Side::Right];
        fn name(self) -> &'static str {
            match self {
                Side::Left => "left",
                Side::Right => "right",
            }
        }
        fn about(self) -> &'static str {
            "a side"
        }
    }

    #[test]
    fn a_value_is_found_by_its_name_and_the_names_list_in_order() {
        assert_eq!(Side::named("right"), Some(Side::Right));
        assert_eq!(Side::named("up"), None);
        assert_eq!(Side::names(), "left, right");
    }
}
