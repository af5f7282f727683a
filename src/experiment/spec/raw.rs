//! The experiment file as TOML says it: every key of the contract with its span, unknown
//! keys refused by line, and the one error shape (file, line, key) that every converter
//! of `spec` uses.

use crate::Error;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::ops::Range;
use std::path::Path;
use toml::Spanned;

/// A scalar or a list of them; a scalar is a list of one.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub(super) enum OneOrMany<T> {
    One(T),
    Many(Vec<T>),
}

impl<T> OneOrMany<T> {
    pub(super) fn into_vec(self) -> Vec<T> {
        match self {
            OneOrMany::One(v) => vec![v],
            OneOrMany::Many(v) => v,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ExpToml {
    pub name: Spanned<String>,
    #[serde(default)]
    pub seed: u64,
    #[serde(default)]
    pub trials: Option<Spanned<usize>>,
    #[serde(default)]
    pub backend: Option<Spanned<String>>,
    #[serde(default)]
    pub stuck: Option<Spanned<String>>,
    #[serde(default)]
    pub policies: Option<Spanned<OneOrMany<String>>>,
    #[serde(default)]
    pub initial_images: Option<Spanned<usize>>,
    #[serde(default)]
    pub initial_image_policies: Option<Spanned<OneOrMany<String>>>,
    #[serde(default)]
    pub site: Vec<Spanned<SiteToml>>,
    #[serde(default)]
    pub sweep: SweepToml,
    #[serde(default)]
    pub planners: Option<Spanned<PlannersRaw>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct PlannersRaw {
    #[serde(default)]
    pub lookahead: Option<LookaheadToml>,
    #[serde(default, rename = "gp-ucb")]
    pub gp_ucb: Option<GpUcbToml>,
}

/// `[planners]` with the span its errors name.
pub(super) struct PlannersToml {
    pub span: Range<usize>,
    pub lookahead: Option<LookaheadToml>,
    pub gp_ucb: Option<GpUcbToml>,
}

impl PlannersToml {
    pub fn from(raw: Option<Spanned<PlannersRaw>>) -> Self {
        match raw {
            None => PlannersToml {
                span: 0..0,
                lookahead: None,
                gp_ucb: None,
            },
            Some(s) => {
                let span = s.span();
                let raw = s.into_inner();
                PlannersToml {
                    span,
                    lookahead: raw.lookahead,
                    gp_ucb: raw.gp_ucb,
                }
            }
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct LookaheadToml {
    pub horizon: Option<usize>,
    pub flat: Option<f64>,
    pub length_scale: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct GpUcbToml {
    pub length_scale: Option<f64>,
    pub noise: Option<f64>,
    pub beta: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct SiteToml {
    pub name: Spanned<String>,
    #[serde(default)]
    pub synthetic: Option<Spanned<String>>,
    #[serde(default)]
    pub rendered: Option<Spanned<String>>,
    #[serde(default)]
    pub site_m: Option<Spanned<f64>>,
    #[serde(default)]
    pub image_px: Option<Spanned<usize>>,
    #[serde(default)]
    pub seed: Option<Spanned<u64>>,
    #[serde(default)]
    pub dim: Option<Spanned<usize>>,
    #[serde(default)]
    pub grid: Option<Spanned<usize>>,
    #[serde(default)]
    pub patch_side: Option<Spanned<usize>>,
    #[serde(default)]
    pub dir: Option<Spanned<String>>,
    #[serde(default)]
    pub species: Option<Spanned<Vec<Spanned<String>>>>,
    #[serde(default)]
    pub clicks: Option<Spanned<BTreeMap<String, Spanned<Vec<String>>>>>,
    #[serde(default)]
    pub initial_cols: Option<Spanned<Vec<usize>>>,
    #[serde(default)]
    pub sigma_target: Option<Spanned<f64>>,
    #[serde(default)]
    pub sigma_context: Option<Spanned<f64>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct SweepToml {
    pub sigma_target: Option<Spanned<OneOrMany<f64>>>,
    pub sigma_context: Option<Spanned<OneOrMany<f64>>>,
    pub tau: Option<Spanned<OneOrMany<u32>>>,
    pub k: Option<Spanned<OneOrMany<usize>>>,
    pub capacity: Option<Spanned<OneOrMany<usize>>>,
    pub candidates: Option<Spanned<OneOrMany<String>>>,
}

/// The 1-based line of a byte offset.
pub(super) fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

/// Parses the file's text, a syntax error or unknown key naming its line.
pub(super) fn parse_toml(text: &str, path: &Path) -> crate::Result<ExpToml> {
    toml::from_str(text).map_err(|e| {
        let message = e.message().replace('\n', " ");
        match e.span() {
            Some(span) => Error::format(
                path,
                format!("line {}: {message}", line_of(text, span.start)),
            ),
            None => Error::format(path, message),
        }
    })
}

/// Errors that name the file, the line and the key.
pub(super) struct Ctx<'a> {
    pub path: &'a Path,
    pub text: &'a str,
    /// The folder that relative paths in the file resolve against.
    pub base: &'a Path,
}

impl Ctx<'_> {
    pub fn err(&self, span: &Range<usize>, key: &str, why: impl std::fmt::Display) -> Error {
        if span.is_empty() && span.start == 0 {
            Error::format(self.path, format!("key {key}: {why}"))
        } else {
            Error::format(
                self.path,
                format!("line {}: key {key}: {why}", line_of(self.text, span.start)),
            )
        }
    }

    pub fn line(&self, span: &Range<usize>) -> usize {
        line_of(self.text, span.start)
    }

    /// A list key's values, or `[default]` where the key is absent; an empty list refused.
    pub fn list_or<T>(
        &self,
        v: Option<Spanned<OneOrMany<T>>>,
        key: &str,
        default: T,
    ) -> crate::Result<(Vec<T>, Range<usize>)> {
        match v {
            None => Ok((vec![default], 0..0)),
            Some(v) => {
                let span = v.span();
                let items = v.into_inner().into_vec();
                if items.is_empty() {
                    return Err(self.err(&span, key, "the list is empty; give at least one value"));
                }
                Ok((items, span))
            }
        }
    }
}
