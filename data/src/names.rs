//! The command-line names of a library enum without clap: [`choices!`](crate::choices)
//! gives it `NAMES`, `name()` and `FromStr` from one table, for the front ends' parsers.

/// `choices!(Type { Variant => "name", ... })`: `Type::NAMES`, `Type::name(self)` and
/// `FromStr for Type` (refusing an unknown name with the list of the known ones).
///
/// ```
/// #[derive(Debug, Clone, Copy, PartialEq, Eq)]
/// enum Colour { Red, Blue }
/// sutureformer_data::choices!(Colour { Red => "red", Blue => "blue" });
/// assert_eq!("blue".parse::<Colour>(), Ok(Colour::Blue));
/// assert_eq!(Colour::Red.name(), "red");
/// assert_eq!(Colour::NAMES, ["red", "blue"]);
/// assert!("green".parse::<Colour>().unwrap_err().contains("red, blue"));
/// ```
#[macro_export]
macro_rules! choices {
    ($ty:ident { $($variant:ident => $name:literal),+ $(,)? }) => {
        impl $ty {
            /// Every value's name, as the command line spells it.
            pub const NAMES: &[&str] = &[$($name),+];

            /// Its name.
            pub const fn name(self) -> &'static str {
                match self {
                    $($ty::$variant => $name,)+
                }
            }
        }

        impl ::core::str::FromStr for $ty {
            type Err = ::std::string::String;

            fn from_str(s: &str) -> ::core::result::Result<Self, ::std::string::String> {
                [$($ty::$variant),+]
                    .into_iter()
                    .find(|v| v.name() == s)
                    .ok_or_else(|| format!("{s:?}: expected one of {}", Self::NAMES.join(", ")))
            }
        }
    };
}
