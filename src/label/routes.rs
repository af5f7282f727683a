//! The label page's HTTP API, which is part of the contract (the page uses it, the tests
//! call it), and the page's embedded assets:
//!
//! - `GET /`, `/app.js`, `/style.css`: the page;
//! - `GET /api/site`: the site's shape, species, images (store order), candidate images and,
//!   where the site has ground truth, its per-cell truth;
//! - `GET /api/images/{name}`: an image of the site, only by a name the site lists, in a
//!   format a browser shows ([`super::images`]);
//! - `GET /api/thumbs/{name}`: its thumbnail, made once and kept in memory;
//! - `GET /api/thumbnail`: the orthomosaic thumbnail, where the site has one;
//! - `POST /api/score`: clicks → the image overlay and the site map;
//! - `POST /api/clicks`: saves `DIR/clicks/<species>.json` atomically;
//! - `POST /api/command`: the survey command for a species' saved clicks at given σ.
//!
//! A bad request gets a 4xx with `{"error": "field …: …", "field": …}`; bodies over
//! [`super::BODY_LIMIT`] get a 413; every other path is a 404.

use super::assets;
use super::images::{Form, Served};
use super::scoring::{self, ScoreRequest};
use super::state::{is_clicks_name, LabelState};
use super::BODY_LIMIT;
use crate::survey::scorer::Thresholds;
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
        .route("/api/thumbs/{name}", get(thumb))
        .route("/api/thumbnail", get(thumbnail))
        .route("/api/score", post(score))
        .route("/api/clicks", post(clicks))
        .route("/api/command", post(command))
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
    let p = state.store.patches();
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
        None => Ok(state.species_default),
        Some(name) => state.species_index(name).ok_or_else(|| {
            ApiError::bad(
                "species",
                format!(
                    "{name:?} is not a species of the site ({})",
                    state.species.join(", ")
                ),
            )
        }),
    }
}

async fn site(State(state): State<Shared>) -> Json<Value> {
    let grid = &state.dir.grid;
    let gt: Option<serde_json::Map<String, Value>> = state.truth.as_ref().map(|_| {
        state
            .species
            .iter()
            .enumerate()
            .map(|(s, name)| (name.clone(), json!(state.gt_cells(s))))
            .collect()
    });
    Json(json!({
        "name": state.name(),
        "rows": grid.rows,
        "cols": grid.cols,
        "grid_side": state.side,
        "size": state.size,
        "species": state.species,
        "images": state.names,
        "thumbnail": state.thumbnail.is_some(),
        "patch_size": state.patch_size,
        "species_default": state.species[state.species_default],
        "sigma": state.thresholds.decimal_f64(),
        "k": state.config.k,
        "seed": state.config.seed,
        "candidate": state.dir.candidate,
        "ground_truth": gt.is_some(),
        "gt": gt,
    }))
}

fn send(served: Served) -> Response {
    ([(header::CONTENT_TYPE, served.mime)], served.bytes).into_response()
}

/// An image of the site in `form`; names the site does not list are a 404.
async fn image_in(state: &LabelState, name: &str, form: Form) -> Result<Response, ApiError> {
    let i = state.image_index(name).ok_or_else(|| {
        ApiError::not_found("name", format!("{name:?} is not an image of the site"))
    })?;
    let served = state
        .images
        .image(i, &state.image_path(i), form)
        .await
        .map_err(ApiError::internal)?;
    Ok(send(served))
}

async fn image(
    State(state): State<Shared>,
    UrlPath(name): UrlPath<String>,
) -> Result<Response, ApiError> {
    image_in(&state, &name, Form::Full).await
}

async fn thumb(
    State(state): State<Shared>,
    UrlPath(name): UrlPath<String>,
) -> Result<Response, ApiError> {
    image_in(&state, &name, Form::Thumb).await
}

async fn thumbnail(State(state): State<Shared>) -> Result<Response, ApiError> {
    let path = state
        .thumbnail
        .clone()
        .ok_or_else(|| ApiError::not_found("thumbnail", "the site has no [images] thumbnail"))?;
    let served = state
        .images
        .ortho(&path)
        .await
        .map_err(ApiError::internal)?;
    Ok(send(served))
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
    let sigma = sigma_of(&state, body.sigma.as_deref())?;
    let sigma = [sigma.target(), sigma.context()];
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
    /// The thresholds the page shows, recorded in the file and used in the printed command
    /// (default: the server's).
    #[serde(default)]
    sigma: Option<Vec<f32>>,
}

/// The species named in a request, checked to name a file under `clicks/`.
fn clicks_species(state: &LabelState, name: &str) -> Result<String, ApiError> {
    let species = species_of(state, Some(name))?;
    let name = state.species[species].clone();
    if !is_clicks_name(&name) {
        return Err(ApiError::bad(
            "species",
            format!("{name:?} cannot name a file under clicks/"),
        ));
    }
    Ok(name)
}

fn sigma_of(state: &LabelState, sigma: Option<&[f32]>) -> Result<Thresholds, ApiError> {
    match sigma {
        Some(s) => {
            Thresholds::from_slice("sigma", s).map_err(|e| ApiError::bad("sigma", e.to_string()))
        }
        None => Ok(state.thresholds),
    }
}

async fn clicks(
    State(state): State<Shared>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<Value>, ApiError> {
    let body: ClicksBody = parse(body)?;
    let name = clicks_species(&state, &body.species)?;
    let image = image_of(&state, &body.image)?;
    let patches = patches_of(&state, &body.patches)?;
    if patches.is_empty() {
        return Err(ApiError::bad("patches", "no patch is selected"));
    }
    let sigma = sigma_of(&state, body.sigma.as_deref())?;
    let file = json!({
        "image": state.names[image],
        "patches": patches,
        "sigma": sigma.decimal_f64(),
        "file": state.image_file(image),
    });
    let path = state.clicks_path(&name);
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
    let command = state.survey_command(&name, &path, sigma);
    Ok(Json(
        json!({"path": path.display().to_string(), "command": command}),
    ))
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct CommandBody {
    species: String,
    #[serde(default)]
    sigma: Option<Vec<f32>>,
}

/// The survey command for the species' clicks file at the thresholds of the moment, so the
/// page's command follows the sliders after a save.
async fn command(
    State(state): State<Shared>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<Value>, ApiError> {
    let body: CommandBody = parse(body)?;
    let name = clicks_species(&state, &body.species)?;
    let sigma = sigma_of(&state, body.sigma.as_deref())?;
    let path = state.clicks_path(&name);
    let command = state.survey_command(&name, &path, sigma);
    Ok(Json(
        json!({"path": path.display().to_string(), "command": command}),
    ))
}
