//! The one rule that turns a class's display name ("Sea Star", "Corallimorph/Urchin") into
//! a slug for file names and unit ids, so every reader names classes alike.

use crate::{Error, Result};

/// A class name's slug: ASCII letters lowercased, ASCII letters and digits kept, every run of
/// anything else (spaces, punctuation, non-ASCII letters) one `-`, and no `-` at either end:
/// "Sea Star" → `sea-star`, "Corallimorph/Urchin" → `corallimorph-urchin`,
/// "  Porites (massive) " → `porites-massive`. A name with no ASCII letter or digit is
/// refused.
pub fn slug(name: &str) -> Result<String> {
    let mut out = String::with_capacity(name.len());
    let mut gap = false;
    for c in name.chars() {
        if c.is_ascii_alphanumeric() {
            if gap && !out.is_empty() {
                out.push('-');
            }
            gap = false;
            out.push(c.to_ascii_lowercase());
        } else {
            gap = true;
        }
    }
    if out.is_empty() {
        return Err(Error::input(
            format!("class name {name:?}"),
            "has no ASCII letter or digit to make a slug of",
        ));
    }
    Ok(out)
}

/// The slugs of several class names, in order; two names with one slug are refused, naming
/// both.
pub fn slugs<S: AsRef<str>>(names: &[S]) -> Result<Vec<String>> {
    let mut seen: std::collections::HashMap<String, &str> = std::collections::HashMap::new();
    let mut out = Vec::with_capacity(names.len());
    for n in names {
        let n = n.as_ref();
        let s = slug(n)?;
        if let Some(prev) = seen.insert(s.clone(), n) {
            if prev != n {
                return Err(Error::input(
                    format!("class names {prev:?} and {n:?}"),
                    format!("both make the slug {s:?}; rename one"),
                ));
            }
        }
        out.push(s);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rule() {
        assert_eq!(slug("Sea Star").unwrap(), "sea-star");
        assert_eq!(slug("Corallimorph/Urchin").unwrap(), "corallimorph-urchin");
        assert_eq!(slug("  Porites (massive) ").unwrap(), "porites-massive");
        assert_eq!(slug("CCA").unwrap(), "cca");
        assert_eq!(slug("Acropora--sp.2").unwrap(), "acropora-sp-2");
        assert_eq!(slug("Montipora é grande").unwrap(), "montipora-grande");
        let e = slug("!!").unwrap_err().to_string();
        assert_eq!(
            e,
            "invalid input class name \"!!\": has no ASCII letter or digit to make a slug of"
        );
        let e = slugs(&["Sea Star", "sea-star"]).unwrap_err().to_string();
        assert!(
            e.contains("\"Sea Star\" and \"sea-star\": both make the slug \"sea-star\""),
            "{e}"
        );
        assert_eq!(slugs(&["A b", "C"]).unwrap(), vec!["a-b", "c"]);
    }
}
