//! A flag's explanation, written out only when somebody reads it. Ten years of days carry
//! thousands of flags; formatting all their sentences cost more than the tests that raised them,
//! and a dashboard's series or a recommendation never shows one.

use std::fmt;
use std::sync::Arc;

use serde::{Serialize, Serializer};

type Write = dyn Fn(&mut fmt::Formatter<'_>) -> fmt::Result + Send + Sync;

/// The sentence of a flag: a closure over the flag's figures that writes it on demand. Shown,
/// compared and serialised as that sentence (a JSON string).
#[derive(Clone)]
pub struct Explanation(Arc<Write>);

impl Explanation {
    /// The explanation `write` writes, e.g. `Explanation::new(move |f| write!(f, "σ0 = {s:.3}"))`.
    pub fn new(
        write: impl Fn(&mut fmt::Formatter<'_>) -> fmt::Result + Send + Sync + 'static,
    ) -> Self {
        Self(Arc::new(write))
    }

    /// This explanation followed by `more`.
    pub fn then(
        self,
        more: impl Fn(&mut fmt::Formatter<'_>) -> fmt::Result + Send + Sync + 'static,
    ) -> Self {
        Self::new(move |f| {
            (self.0)(f)?;
            more(f)
        })
    }

    /// Whether the sentence contains `pattern`.
    pub fn contains(&self, pattern: &str) -> bool {
        self.to_string().contains(pattern)
    }
}

impl fmt::Display for Explanation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        (self.0)(f)
    }
}

impl fmt::Debug for Explanation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(&self.to_string(), f)
    }
}

impl PartialEq for Explanation {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.0, &other.0) || self.to_string() == other.to_string()
    }
}

impl From<String> for Explanation {
    fn from(text: String) -> Self {
        Self::new(move |f| f.write_str(&text))
    }
}

impl Serialize for Explanation {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_explanation_is_its_sentence_in_every_form() {
        let sigma0 = 1.23456;
        let e = Explanation::new(move |f| write!(f, "σ0 = {sigma0:.3}")).then(|f| f.write_str("!"));
        assert_eq!(e.to_string(), "σ0 = 1.235!");
        assert_eq!(format!("{e:?}"), "\"σ0 = 1.235!\"");
        assert_eq!(serde_json::to_string(&e).unwrap(), "\"σ0 = 1.235!\"");
        assert!(e.contains("1.235") && !e.contains("1.234"));
        assert_eq!(e, Explanation::from("σ0 = 1.235!".to_string()));
        assert_ne!(e, Explanation::from("σ0 = 1.234!".to_string()));
    }
}
