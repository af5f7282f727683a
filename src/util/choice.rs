//! The library's closed choices (a site kind, a backend, a stuck rule, a runtime…) by the
//! names the command line and the files spell them, so that the library parses and prints
//! them without a command-line crate; `cli` turns a [`Choice`] into a flag's values.

/// A type with a fixed set of named values.
pub trait Choice: Copy + PartialEq + Send + Sync + 'static {
    /// Every value, in the order help lists them.
    fn every() -> &'static [Self];
    /// The value's name as typed.
    fn choice_name(self) -> &'static str;
    /// One line of help for the value.
    fn choice_help(self) -> &'static str;
    /// The value named `name`.
    fn from_choice_name(name: &str) -> Option<Self> {
        Self::every()
            .iter()
            .copied()
            .find(|v| v.choice_name() == name)
    }
}

/// Implements [`Choice`] and `Display` (the name) for an enum from its `ALL` constant, its
/// `name` method and one help line per value.
macro_rules! named_choice {
    ($ty:ty, { $($value:path => $help:expr),+ $(,)? }) => {
        impl $crate::util::choice::Choice for $ty {
            fn every() -> &'static [Self] {
                &<$ty>::ALL
            }
            fn choice_name(self) -> &'static str {
                <$ty>::name(self)
            }
            fn choice_help(self) -> &'static str {
                match self {
                    $($value => $help),+
                }
            }
        }
        impl std::fmt::Display for $ty {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(<$ty>::name(*self))
            }
        }
    };
}
pub(crate) use named_choice;
