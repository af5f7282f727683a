//! The experiment file's run-wide keys: the backend and the two policy lists, parsed into
//! their types once, so nothing downstream reads a policy or backend name again.

use super::raw::{Ctx, OneOrMany};
use crate::score::backend::BackendChoice;
use crate::survey::policy::{parse_policies, Policy, StuckRule};
use crate::Result;
use toml::Spanned;

/// The policies a unit runs: the paper's set (`"all"`), or a list as written and parsed.
#[derive(Debug, Clone)]
pub enum PolicySet {
    All,
    Listed {
        /// The entries as the file wrote them: the experiment's identity.
        written: Vec<String>,
        policies: Vec<Policy>,
    },
}

impl PartialEq for PolicySet {
    fn eq(&self, other: &Self) -> bool {
        self.written() == other.written()
    }
}

impl PolicySet {
    /// The entries as written (`["all"]` for the paper's set).
    pub fn written(&self) -> Vec<String> {
        match self {
            PolicySet::All => vec!["all".to_string()],
            PolicySet::Listed { written, .. } => written.clone(),
        }
    }

    /// The policies, the lawnmower first.
    pub fn policies(&self) -> Vec<Policy> {
        match self {
            PolicySet::All => Policy::paper(),
            PolicySet::Listed { policies, .. } => policies.clone(),
        }
    }
}

/// `backend`: `auto` where absent.
pub(super) fn backend(cx: &Ctx<'_>, b: Option<Spanned<String>>) -> Result<BackendChoice> {
    let Some(b) = b else {
        return Ok(BackendChoice::default());
    };
    BackendChoice::from_name(&b.get_ref().to_ascii_lowercase()).ok_or_else(|| {
        cx.err(
            &b.span(),
            "backend",
            format!("{:?}: use auto, gpu, cpu or cpu-f32", b.get_ref()),
        )
    })
}

/// `stuck`: what a boxed-in greedy trial does; the paper's random step where absent.
pub(super) fn stuck(cx: &Ctx<'_>, s: Option<Spanned<String>>) -> Result<StuckRule> {
    let Some(s) = s else {
        return Ok(StuckRule::RandomStep);
    };
    StuckRule::from_name(s.get_ref()).ok_or_else(|| {
        let known: Vec<&str> = StuckRule::ALL.iter().map(|r| r.name()).collect();
        cx.err(
            &s.span(),
            "stuck",
            format!("{:?}: use {}", s.get_ref(), known.join(" or ")),
        )
    })
}

/// `policies` or `initial_image_policies`: `"all"` alone, or a list `parse_policies` reads.
pub(super) fn policy_set(
    cx: &Ctx<'_>,
    p: Spanned<OneOrMany<String>>,
    key: &str,
) -> Result<PolicySet> {
    let span = p.span();
    let list = p.into_inner().into_vec();
    if list.is_empty() {
        return Err(cx.err(&span, key, "the list is empty"));
    }
    if list.iter().any(|s| s == "all") {
        if list.len() != 1 {
            return Err(cx.err(&span, key, "\"all\" stands alone"));
        }
        return Ok(PolicySet::All);
    }
    let policies = parse_policies(&list).map_err(|e| cx.err(&span, key, e))?;
    Ok(PolicySet::Listed {
        written: list,
        policies,
    })
}
