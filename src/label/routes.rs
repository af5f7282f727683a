//! The label page's HTTP API, which is part of the contract (the page uses it, the tests
//! call it), and the page's embedded assets:
//!
//! - `GET /`, `/app.js`, `/style.css`: the page;
//! - `GET /api/site`: the site's shape, species, images (store order) and per-cell ground
//!   truth and candidate images;
//! - `GET /api/images/{name}`: an image file of the site, only by a name the site lists;
//! - `GET /api/thumbnail`: the orthomosaic thumbnail, where the site has one;
//! - `POST /api/score`: clicks → the image overlay and the site map;
//! - `POST /api/clicks`: saves `DIR/clicks/<species>.json` atomically.
//!
//! A bad request gets a 4xx with `{"error": "field …: …", "field": …}`; bodies over
//! [`super::BODY_LIMIT`] get a 413; every other path is a 404.

use super::assets;
use super::scoring::{self, ScoreRequest};
use super::state::{check_sigma, LabelState};
use super::BODY_LIMIT;
use crate::util::atomic::write_atomic;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{DefaultBodyLimit, Path as UrlPath, State};
use axum::http::{header, StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::de::DeserializeOwned;
use serde_json::{json, Value};
use std::sync::Arc;

type Shared = Arc<LabelState>;

/// A refused request: its status, the field at fault and why.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiError {
    pub status: StatusCode,
    pub field: String,
    pub why: String,
}

impl ApiError {
    fn bad(field: impl Into<String>, why: impl Into<String>) -> Self {
        Self {
            status: StatusCode::BAD_REQUEST,
            field: field.into(),
            why: why.into(),
        }
    }
    fn not_found(field: impl Into<String>, why: impl Into<String>) -> Self {
        Self {
            status: StatusCode::NOT_FOUND,
            field: field.into(),
            why: why.into(),
        }
    }
    fn internal(e: impl std::fmt::Display) -> Self {
        Self {
            status: StatusCode::INTERNAL_SERVER_ERROR,
            field: "server".into(),
            why: e.to_string(),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = json!({
            "error": format!("field {}: {}", self.field, self.why),
            "field": self.field,
        });
        (self.status, Json(body)).into_response()
    }
}

/// The router over `state`.
pub fn router(state: Shared) -> Router {
    Router::new()
        .route("/", get(|| async { asset("index.html") }))
        .route("/app.js", get(|| async { asset("app.js") }))
        .route("/style.css", get(|| async { asset("style.css") }))
        .route("/api/site", get(site))
        .route("/api/images/{name}", get(image))
        .route("/api/thumbnail", get(thumbnail))
        .route("/api/score", post(score))
        .route("/api/clicks", post(clicks))
        .fallback(|uri: Uri| async move {
            ApiError::not_found(
                "path",
                format!("{} is not a route of this page", uri.path()),
            )
        })
        .layer(DefaultBodyLimit::max(BODY_LIMIT))
        .with_state(state)
}

fn asset(name: &str) -> Response {
    match assets::get(name) {
        Some((bytes, mime)) => (
            [
                (header::CONTENT_TYPE, mime),
                (header::CACHE_CONTROL, "no-store"),
            ],
            bytes,
        )
            .into_response(),
        None => ApiError::not_found("path", format!("/{name}")).into_response(),
    }
}

/// Parses a JSON body, naming the field at fault (`patches[2]`), or the body itself.
fn parse<T: DeserializeOwned>(body: Result<Bytes, BytesRejection>) -> Result<T, ApiError> {
    let bytes = body.map_err(|e| ApiError {
        status: e.status(),
        field: "body".into(),
        why: if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            format!("larger than {BODY_LIMIT} bytes")
        } else {
            e.body_text()
        },
    })?;
    let de = &mut serde_json::Deserializer::from_slice(&bytes);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        let why = inner.to_string();
        if inner.is_syntax() || inner.is_eof() {
            ApiError::bad("body", format!("not JSON: {why}"))
        } else if path == "." {
            // A missing or unknown top-level field: serde names it in the message.
            let field = top_level_field(&why).unwrap_or("body").to_string();
            ApiError::bad(field, why)
        } else {
            ApiError::bad(path, why)
        }
    })
}

/// The backquoted name in serde's "missing field `x`" / "unknown field `x`" messages.
fn top_level_field(why: &str) -> Option<&str> {
    let start = why.find('`')? + 1;
    let len = why[start..].find('`')?;
    Some(&why[start..start + len])
}

/// The index of the image named in a request, or a 400 naming `image`.
fn image_of(state: &LabelState, name: &str) -> Result<usize, ApiError> {
    state
        .image_index(name)
        .ok_or_else(|| ApiError::bad("image", format!("{name:?} is not an image of the site")))
}

/// Checks patch indices against the grid, merging duplicates (order kept).
fn patches_of(state: &LabelState, patches: &[usize]) -> Result<Vec<usize>, ApiError> {
    let p = state.site.store.patches();
    let mut out = Vec::with_capacity(patches.len());
    for (k, &q) in patches.iter().enumerate() {
        if q >= p {
            return Err(ApiError::bad(
                format!("patches[{k}]"),
                format!("{q} is not a patch of a {p}-patch image (0..{p})"),
            ));
        }
        if !out.contains(&q) {
            out.push(q);
        }
    }
    Ok(out)
}

fn species_of(state: &LabelState, name: Option<&str>) -> Result<usize, ApiError> {
    match name {
        None => Ok(state.species),
        Some(name) => state.species_index(name).ok_or_else(|| {
            ApiError::bad(
                "species",
                format!(
                    "{name:?} is not a species of the site ({})",
                    state.site.species.join(", ")
                ),
            )
        }),
    }
}

async fn site(State(state): State<Shared>) -> Json<Value> {
    let site = &state.site;
    let cells = site.grid.cells();
    let gt: serde_json::Map<String, Value> = site
        .species
        .iter()
        .enumerate()
        .map(|(s, name)| {
            let per_cell: Vec<f64> = (0..cells).map(|c| site.gt(c, s)).collect();
            (name.clone(), json!(per_cell))
        })
        .collect();
    Json(json!({
        "name": site.name,
        "rows": site.grid.rows,
        "cols": site.grid.cols,
        "grid_side": state.side,
        "size": state.size,
        "species": site.species,
        "images": state.names,
        "thumbnail": state.thumbnail.is_some(),
        "patch_size": state.patch_size,
        "species_default": site.species[state.species],
        "sigma": state.config.sigma,
        "k": state.config.k,
        "seed": state.config.seed,
        "candidate": site.candidate,
        "gt": gt,
    }))
}

fn mime_of(name: &str) -> &'static str {
    let lower = name.to_ascii_lowercase();
    match lower.rsplit('.').next() {
        Some("jpg" | "jpeg") => "image/jpeg",
        Some("png") => "image/png",
        Some("tif" | "tiff") => "image/tiff",
        _ => "application/octet-stream",
    }
}

async fn send_file(path: std::path::PathBuf, mime: &'static str) -> Result<Response, ApiError> {
    let bytes = tokio::fs::read(&path)
        .await
        .map_err(|e| ApiError::internal(format!("read {}: {e}", path.display())))?;
    Ok(([(header::CONTENT_TYPE, mime)], bytes).into_response())
}

async fn image(
    State(state): State<Shared>,
    UrlPath(name): UrlPath<String>,
) -> Result<Response, ApiError> {
    let i = state.image_index(&name).ok_or_else(|| {
        ApiError::not_found("name", format!("{name:?} is not an image of the site"))
    })?;
    send_file(state.image_path(i), mime_of(&name)).await
}

async fn thumbnail(State(state): State<Shared>) -> Result<Response, ApiError> {
    let path = state
        .thumbnail
        .clone()
        .ok_or_else(|| ApiError::not_found("thumbnail", "the site has no [images] thumbnail"))?;
    let name = path.display().to_string();
    send_file(path, mime_of(&name)).await
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ScoreBody {
    image: String,
    patches: Vec<usize>,
    #[serde(default)]
    sigma: Option<Vec<f32>>,
    #[serde(default)]
    species: Option<String>,
    /// Whether to compute the site map too (default true); the page asks for the overlay
    /// alone first, so it shows at once.
    #[serde(default)]
    map: Option<bool>,
}

async fn score(
    State(state): State<Shared>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<Value>, ApiError> {
    let body: ScoreBody = parse(body)?;
    let image = image_of(&state, &body.image)?;
    let patches = patches_of(&state, &body.patches)?;
    let sigma = match &body.sigma {
        Some(s) => check_sigma("sigma", s).map_err(|e| ApiError::bad("sigma", e.to_string()))?,
        None => state.config.sigma,
    };
    let species = species_of(&state, body.species.as_deref())?;
    let req = ScoreRequest {
        image,
        patches,
        sigma,
        species,
        map: body.map.unwrap_or(true),
    };
    let worker = state.clone();
    let scored = tokio::task::spawn_blocking(move || scoring::score(&worker, &req))
        .await
        .map_err(ApiError::internal)?
        .map_err(ApiError::internal)?;
    let cells = scored
        .cells
        .as_ref()
        .map(|(t, c)| json!({"target": t, "context": c}));
    Ok(Json(json!({
        "target": scored.target,
        "classes": scored.classes,
        "cells": cells,
        "context_sample": scored.context_sample,
        "timing_ms": {"overlay": scored.overlay_ms, "map": scored.map_ms},
    })))
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ClicksBody {
    species: String,
    image: String,
    patches: Vec<usize>,
    /// The thresholds the page shows, for the printed command (default: the server's).
    #[serde(default)]
    sigma: Option<Vec<f32>>,
}

async fn clicks(
    State(state): State<Shared>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<Value>, ApiError> {
    let body: ClicksBody = parse(body)?;
    let species = species_of(&state, Some(&body.species))?;
    let name = state.site.species[species].clone();
    if name.is_empty()
        || name.starts_with('.')
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
    {
        return Err(ApiError::bad(
            "species",
            format!("{name:?} cannot name a file under clicks/"),
        ));
    }
    let image = image_of(&state, &body.image)?;
    let patches = patches_of(&state, &body.patches)?;
    if patches.is_empty() {
        return Err(ApiError::bad("patches", "no patch is selected"));
    }
    let sigma = match &body.sigma {
        Some(s) => check_sigma("sigma", s).map_err(|e| ApiError::bad("sigma", e.to_string()))?,
        None => state.config.sigma,
    };
    let file = json!({"image": state.names[image], "patches": patches});
    let path = state.clicks_path(&name);
    let path = std::path::absolute(&path).unwrap_or(path);
    let text = serde_json::to_string_pretty(&file).map_err(ApiError::internal)? + "\n";
    let target = path.clone();
    tokio::task::spawn_blocking(move || {
        if let Some(dir) = target.parent() {
            std::fs::create_dir_all(dir)
                .map_err(|e| crate::Error::io("create directory", dir, e))?;
        }
        write_atomic(&target, text.as_bytes())
    })
    .await
    .map_err(ApiError::internal)?
    .map_err(ApiError::internal)?;
    let command = state.simulate_command(&name, &path, sigma);
    Ok(Json(
        json!({"path": path.display().to_string(), "command": command}),
    ))
}
