//! Agisoft Metashape's camera XML (`File → Export → Cameras`, document versions 1.2 to 2.x),
//! read into typed camera poses, because a real survey's image positions and orientations
//! live there and nowhere else.
//!
//! The frames, as Metashape writes them:
//! - a camera's `<transform>` maps the camera frame (OpenCV's: x right, y down, z forward)
//!   into its component's frame, or the chunk's where the camera has no `component_id`;
//! - a component's `<transform>` (rotation, translation, scale) maps that into the chunk's
//!   frame, and the chunk's `<transform>` maps the chunk's frame into the world;
//! - the chunk's `<reference>` CRS says what the world is: with `LOCAL_CS` it is the metric
//!   chunk frame; with a geographic or projected CRS it is geocentric (ECEF, WGS 84), to be
//!   converted into the CRS by the caller ([`crate::import::crs`]). Without a `<reference>`
//!   the world frame is what the transforms give ([`WorldFrame::Unknown`]).
//!
//! Cameras that cannot be placed (no transform: not aligned; disabled; stereo slaves without
//! a pose of their own) are skipped and counted by reason, with their labels.

use crate::import::crs::Crs;
use crate::{Error, Result};
use glam::{DMat3, DMat4, DVec3, DVec4};
use roxmltree::{Document, Node};
use std::collections::BTreeMap;
use std::path::Path;

/// The largest camera XML read (256 MiB: a 4000-camera export is about 4 MiB, and the parsed
/// tree takes a few times the text).
pub const MAX_XML_BYTES: u64 = 256 << 20;

/// Pinhole intrinsics in pixels, with the principal point measured from the image's
/// top-left corner (pixel centres at half-integers), as OpenCV's `K` holds them.
#[derive(Debug, Clone, PartialEq)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    /// Focal length along x, in pixels (Metashape's `f + b1`).
    pub fx: f64,
    /// Focal length along y, in pixels (Metashape's `f`).
    pub fy: f64,
    /// Skew (Metashape's `b2`), in pixels.
    pub skew: f64,
    /// Principal point, in pixels from the top-left corner (`width / 2 + cx`).
    pub cx: f64,
    pub cy: f64,
    /// Radial distortion `k1..k4` (zero where absent).
    pub k: [f64; 4],
    /// Tangential distortion `p1, p2` (zero where absent).
    pub p: [f64; 2],
}

/// One sensor (a camera model shared by images).
#[derive(Debug, Clone, PartialEq)]
pub struct Sensor {
    pub id: u32,
    pub label: String,
    /// Metashape's sensor type: `frame`, `fisheye`, `spherical`, …
    pub kind: String,
    pub intrinsics: Intrinsics,
    /// Whether the intrinsics come from a `<calibration>` (else from `pixel_width` and
    /// `focal_length`, with the principal point at the centre).
    pub calibrated: bool,
}

/// What the chunk's world frame is.
#[derive(Debug, Clone, PartialEq)]
pub enum WorldFrame {
    /// `LOCAL_CS`: the metric chunk frame.
    Local,
    /// A geographic, projected or geocentric CRS: the world frame is ECEF (WGS 84).
    Ecef,
    /// No `<reference>`: whatever the transforms give.
    Unknown,
}

/// The chunk's `<reference>` CRS, as written, with the EPSG code of its outermost
/// `AUTHORITY` where it has one.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceCrs {
    pub wkt: String,
    pub epsg: Option<u32>,
}

/// One placed camera.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    pub id: u32,
    pub label: String,
    pub sensor_id: u32,
    /// The camera centre in the world frame.
    pub centre: DVec3,
    /// Camera → world rotation (orthonormal, det +1); columns are the camera's x, y, z axes.
    pub rotation: DMat3,
    pub intrinsics: Intrinsics,
}

impl Camera {
    /// The camera's centre and camera → grid rotation in `crs`, from the world frame the
    /// export placed it in (`world`: the set's [`WorldFrame`], or what the caller knows it to
    /// be where the file has no `<reference>`). A local frame passes through unchanged; an
    /// ECEF one is converted, the rotation turned into the CRS's grid axes at the centre.
    pub fn in_crs(&self, world: &WorldFrame, crs: Crs) -> Result<(DVec3, DMat3)> {
        let why = |w: &str| Error::input(format!("camera {:?}", self.label), w.to_string());
        match (world, crs) {
            (WorldFrame::Local, Crs::Local) => Ok((self.centre, self.rotation)),
            (WorldFrame::Local, _) => Err(why(
                "placed in a local frame (LOCAL_CS), which converts to no geodetic CRS",
            )),
            (WorldFrame::Ecef, Crs::Local) => Err(why(
                "placed in ECEF, which converts to no local frame; give the orthomosaic's CRS",
            )),
            (WorldFrame::Ecef, c) => {
                let centre = c.from_ecef(self.centre)?;
                let grid = c.grid_frame_at(self.centre)?;
                Ok((centre, grid * self.rotation))
            }
            (WorldFrame::Unknown, _) => Err(why(
                "the export has no <reference> CRS, so its world frame is unknown; say which it is",
            )),
        }
    }
}

/// Why a camera was left out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum SkipReason {
    /// No `<transform>`: not aligned.
    NotAligned,
    /// `enabled="false"`.
    Disabled,
    /// A stereo or multi-camera slave without a transform of its own.
    SlaveWithoutPose,
}

impl SkipReason {
    pub fn describe(self) -> &'static str {
        match self {
            SkipReason::NotAligned => "not aligned (no transform)",
            SkipReason::Disabled => "disabled",
            SkipReason::SlaveWithoutPose => "stereo slave without a pose",
        }
    }
}

/// A whole camera export: the first enabled chunk's sensors and placed cameras.
#[derive(Debug, Clone)]
pub struct CameraSet {
    /// The document's `version` attribute, e.g. `2.0.0`.
    pub version: String,
    pub frame: WorldFrame,
    pub reference: Option<ReferenceCrs>,
    pub sensors: Vec<Sensor>,
    pub cameras: Vec<Camera>,
    /// Cameras left out, by reason, with their labels in file order.
    pub skipped: BTreeMap<SkipReason, Vec<String>>,
}

impl CameraSet {
    /// How many cameras were left out, all reasons together.
    pub fn skipped_count(&self) -> usize {
        self.skipped.values().map(Vec::len).sum()
    }
}

/// Reads a camera XML file (refusing a non-regular file or one over [`MAX_XML_BYTES`]).
pub fn read_cameras(path: &Path) -> Result<CameraSet> {
    crate::util::inputs::check_regular_file(path, "camera XML", MAX_XML_BYTES)?;
    let text = std::fs::read_to_string(path).map_err(|e| Error::io("read", path, e))?;
    parse_cameras(path, &text)
}

/// Parses camera XML text; `path` names the file in errors.
pub fn parse_cameras(path: &Path, text: &str) -> Result<CameraSet> {
    let bad = |why: String| Error::format(path, why);
    let doc = Document::parse(text).map_err(|e| bad(format!("not XML: {e}")))?;
    let root = doc.root_element();
    if root.tag_name().name() != "document" {
        return Err(bad(format!(
            "root element is <{}>, want <document>",
            root.tag_name().name()
        )));
    }
    let version = root
        .attribute("version")
        .ok_or_else(|| bad("<document> has no version attribute".into()))?
        .to_string();
    check_version(&version).map_err(|why| bad(format!("document version {version}: {why}")))?;

    let chunks: Vec<Node> = children(root, "chunk").collect();
    let chunk = chunks
        .iter()
        .find(|c| !is_disabled(c))
        .copied()
        .ok_or_else(|| bad("no enabled <chunk>".into()))?;
    let chunk_name = match chunk.attribute("label") {
        Some(l) => format!("chunk \"{l}\""),
        None => "chunk".to_string(),
    };

    let reference = child(chunk, "reference")
        .and_then(|r| r.text())
        .map(str::trim)
        .filter(|t| !t.is_empty())
        .map(|wkt| ReferenceCrs {
            wkt: wkt.to_string(),
            epsg: outer_epsg(wkt),
        });
    let frame = match &reference {
        None => WorldFrame::Unknown,
        Some(r) => classify_wkt(&r.wkt).ok_or_else(|| {
            bad(format!(
                "{chunk_name}: reference: unknown CRS kind in {:?}",
                short(&r.wkt)
            ))
        })?,
    };

    let chunk_tf = match child(chunk, "transform") {
        Some(t) => similarity(t).map_err(|why| bad(format!("{chunk_name}: transform: {why}")))?,
        None => DMat4::IDENTITY,
    };

    let mut sensors = Vec::new();
    if let Some(s) = child(chunk, "sensors") {
        for node in children(s, "sensor") {
            sensors.push(sensor(node).map_err(bad)?);
        }
    }
    let mut components = BTreeMap::new();
    if let Some(c) = child(chunk, "components") {
        for node in children(c, "component") {
            let id = id_attr(node, "id").map_err(|why| bad(format!("component: {why}")))?;
            let name = format!("component {id}");
            let tf = match child(node, "transform") {
                Some(t) => similarity(t).map_err(|why| bad(format!("{name}: transform: {why}")))?,
                None => DMat4::IDENTITY,
            };
            components.insert(id, tf);
        }
    }

    let mut cameras = Vec::new();
    let mut skipped: BTreeMap<SkipReason, Vec<String>> = BTreeMap::new();
    if let Some(cams) = child(chunk, "cameras") {
        // Cameras sit directly under <cameras> or inside <group>s (1.5 and later).
        for node in cams.descendants().filter(|n| n.has_tag_name("camera")) {
            let label = node.attribute("label").unwrap_or("").to_string();
            let id =
                id_attr(node, "id").map_err(|why| bad(format!("camera \"{label}\": {why}")))?;
            let name = format!("camera \"{label}\" (id {id})");
            let transform = child(node, "transform");
            let reason = if is_disabled(&node) {
                Some(SkipReason::Disabled)
            } else if transform.is_none() {
                let slave = node
                    .attribute("master_id")
                    .is_some_and(|m| m.trim() != id.to_string());
                Some(if slave {
                    SkipReason::SlaveWithoutPose
                } else {
                    SkipReason::NotAligned
                })
            } else {
                None
            };
            if let Some(r) = reason {
                skipped.entry(r).or_default().push(label);
                continue;
            }
            let sensor_id =
                id_attr(node, "sensor_id").map_err(|why| bad(format!("{name}: {why}")))?;
            let sensor = sensors
                .iter()
                .find(|s| s.id == sensor_id)
                .ok_or_else(|| bad(format!("{name}: sensor {sensor_id} is not in <sensors>")))?;
            let cam_tf = matrix(transform.expect("checked above"))
                .map_err(|why| bad(format!("{name}: transform {why}")))?;
            let comp_tf = match node.attribute("component_id") {
                None => DMat4::IDENTITY,
                Some(c) => {
                    let cid: u32 = c
                        .trim()
                        .parse()
                        .map_err(|_| bad(format!("{name}: component_id {c:?} is not a number")))?;
                    *components.get(&cid).ok_or_else(|| {
                        bad(format!("{name}: component {cid} is not in <components>"))
                    })?
                }
            };
            let world = chunk_tf * comp_tf * cam_tf;
            let (centre, rotation) =
                split_pose(&world).map_err(|why| bad(format!("{name}: pose {why}")))?;
            cameras.push(Camera {
                id,
                label,
                sensor_id,
                centre,
                rotation,
                intrinsics: sensor.intrinsics.clone(),
            });
        }
    }
    Ok(CameraSet {
        version,
        frame,
        reference,
        sensors,
        cameras,
        skipped,
    })
}

/// Accepts versions 1.2 to 2.x.
fn check_version(v: &str) -> std::result::Result<(), String> {
    let mut parts = v.trim().split('.');
    let major: u32 = parts
        .next()
        .and_then(|p| p.parse().ok())
        .ok_or("not a version number")?;
    let minor: u32 = parts.next().and_then(|p| p.parse().ok()).unwrap_or(0);
    match (major, minor) {
        (1, m) if m >= 2 => Ok(()),
        (2, _) => Ok(()),
        _ => Err("unsupported (this reader knows 1.2 to 2.x)".into()),
    }
}

fn children<'a, 'i>(n: Node<'a, 'i>, tag: &'static str) -> impl Iterator<Item = Node<'a, 'i>> {
    n.children().filter(move |c| c.has_tag_name(tag))
}

fn child<'a, 'i>(n: Node<'a, 'i>, tag: &'static str) -> Option<Node<'a, 'i>> {
    children(n, tag).next()
}

fn is_disabled(n: &Node) -> bool {
    matches!(n.attribute("enabled").map(str::trim), Some("false" | "0"))
}

fn id_attr(n: Node, attr: &str) -> std::result::Result<u32, String> {
    let v = n
        .attribute(attr)
        .ok_or_else(|| format!("no {attr} attribute"))?;
    v.trim()
        .parse()
        .map_err(|_| format!("{attr} {v:?} is not a number"))
}

/// The kind of CRS a WKT (1 or 2) names by its outermost keyword.
fn classify_wkt(wkt: &str) -> Option<WorldFrame> {
    let head = wkt
        .trim_start()
        .split('[')
        .next()?
        .trim()
        .to_ascii_uppercase();
    match head.as_str() {
        "LOCAL_CS" | "ENGCRS" | "ENGINEERINGCRS" => Some(WorldFrame::Local),
        "GEOGCS" | "GEOGCRS" | "GEOGRAPHICCRS" | "PROJCS" | "PROJCRS" | "PROJECTEDCRS"
        | "GEOCCS" | "GEODCRS" | "GEODETICCRS" | "COMPD_CS" | "COMPOUNDCRS" => {
            Some(WorldFrame::Ecef)
        }
        _ => None,
    }
}

/// The EPSG code of the outermost `AUTHORITY["EPSG","n"]` (WKT1, last at depth 1) or
/// `ID["EPSG",n]` (WKT2).
pub(crate) fn outer_epsg(wkt: &str) -> Option<u32> {
    let mut depth = 0i32;
    let mut found = None;
    let bytes = wkt.as_bytes();
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'[' | b'(' => depth += 1,
            b']' | b')' => depth -= 1,
            _ => {
                if depth == 1 {
                    let rest = &wkt[i..];
                    let upper = rest.get(..10).unwrap_or(rest).to_ascii_uppercase();
                    let skip = if upper.starts_with("AUTHORITY[") {
                        10
                    } else if upper.starts_with("ID[") {
                        3
                    } else {
                        0
                    };
                    if skip > 0 {
                        let inner = &rest[skip..];
                        let end = inner.find(']').unwrap_or(inner.len());
                        let fields: Vec<&str> = inner[..end]
                            .split(',')
                            .map(|f| f.trim().trim_matches('"'))
                            .collect();
                        if fields.len() >= 2 && fields[0].eq_ignore_ascii_case("EPSG") {
                            found = fields[1].parse().ok();
                        }
                    }
                }
            }
        }
        i += 1;
    }
    found
}

fn short(s: &str) -> String {
    s.chars().take(40).collect()
}

/// Finite numbers from whitespace-separated text, exactly `want` of them.
fn numbers(text: &str, want: usize) -> std::result::Result<Vec<f64>, String> {
    let mut out = Vec::with_capacity(want);
    for (n, tok) in text.split_whitespace().enumerate() {
        if n >= want {
            let count = text.split_whitespace().count();
            return Err(format!("has {count} numbers, want {want}"));
        }
        let v: f64 = tok
            .parse()
            .map_err(|_| format!("{tok:?} is not a number"))?;
        if !v.is_finite() {
            return Err(format!("holds {tok}, want finite numbers"));
        }
        out.push(v);
    }
    if out.len() != want {
        return Err(format!("has {} numbers, want {want}", out.len()));
    }
    Ok(out)
}

/// A camera's `<transform>`: 16 numbers, row-major, an affine bottom row.
fn matrix(node: Node) -> std::result::Result<DMat4, String> {
    let v = numbers(node.text().unwrap_or(""), 16)?;
    let m = DMat4::from_cols_array(&[
        v[0], v[4], v[8], v[12], v[1], v[5], v[9], v[13], v[2], v[6], v[10], v[14], v[3], v[7],
        v[11], v[15],
    ]);
    let bottom = [v[12], v[13], v[14], v[15]];
    if bottom != [0.0, 0.0, 0.0, 1.0] {
        return Err(format!("bottom row is {bottom:?}, want [0, 0, 0, 1]"));
    }
    Ok(m)
}

/// A chunk's or component's `<transform>` with `<rotation>` (9, row-major), `<translation>`
/// (3) and `<scale>` (1), each optional; or, in some exports, a bare 16-number matrix.
fn similarity(node: Node) -> std::result::Result<DMat4, String> {
    let has_parts = ["rotation", "translation", "scale"]
        .iter()
        .any(|t| child(node, t).is_some());
    if !has_parts {
        return matrix(node);
    }
    let rot = match child(node, "rotation") {
        Some(r) => {
            let v = numbers(r.text().unwrap_or(""), 9).map_err(|e| format!("rotation {e}"))?;
            DMat3::from_cols_array(&[v[0], v[3], v[6], v[1], v[4], v[7], v[2], v[5], v[8]])
        }
        None => DMat3::IDENTITY,
    };
    let t = match child(node, "translation") {
        Some(r) => {
            let v = numbers(r.text().unwrap_or(""), 3).map_err(|e| format!("translation {e}"))?;
            DVec3::new(v[0], v[1], v[2])
        }
        None => DVec3::ZERO,
    };
    let s = match child(node, "scale") {
        Some(r) => numbers(r.text().unwrap_or(""), 1).map_err(|e| format!("scale {e}"))?[0],
        None => 1.0,
    };
    if s <= 0.0 {
        return Err(format!("scale is {s}, want > 0"));
    }
    check_rotation(&rot).map_err(|e| format!("rotation {e}"))?;
    let m3 = rot * s;
    Ok(DMat4::from_cols(
        m3.x_axis.extend(0.0),
        m3.y_axis.extend(0.0),
        m3.z_axis.extend(0.0),
        t.extend(1.0),
    ))
}

/// Refuses a 3×3 that is not a rotation to within 1e-6 (Metashape writes 10 digits).
fn check_rotation(r: &DMat3) -> std::result::Result<(), String> {
    let d = r.determinant();
    if d.abs() < 1e-12 {
        return Err("is singular".into());
    }
    let err = (r.transpose() * *r - DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs()));
    if err > 1e-6 || d < 0.0 {
        return Err(format!(
            "is not a rotation (|RᵀR − I| = {err:.2e}, det = {d:.6})"
        ));
    }
    Ok(())
}

/// The camera centre and camera → world rotation of a composed similarity.
fn split_pose(m: &DMat4) -> std::result::Result<(DVec3, DMat3), String> {
    let m3 = DMat3::from_mat4(*m);
    let det = m3.determinant();
    if !det.is_finite() || det.abs() < 1e-18 {
        return Err(format!("is singular (det {det:e})"));
    }
    let scale = det.abs().cbrt();
    let r = m3 * (1.0 / scale);
    check_rotation(&r)?;
    let c = *m * DVec4::new(0.0, 0.0, 0.0, 1.0);
    if !c.is_finite() {
        return Err("gives a non-finite centre".into());
    }
    Ok((c.truncate(), r))
}

fn sensor(node: Node) -> std::result::Result<Sensor, String> {
    let label = node.attribute("label").unwrap_or("").to_string();
    let id = id_attr(node, "id").map_err(|e| format!("sensor \"{label}\": {e}"))?;
    let name = format!("sensor \"{label}\" (id {id})");
    let kind = node.attribute("type").unwrap_or("frame").to_string();
    let resolution = |n: Node| -> std::result::Result<(u32, u32), String> {
        let r = child(n, "resolution").ok_or_else(|| format!("{name}: no <resolution>"))?;
        let dim = |a: &str| -> std::result::Result<u32, String> {
            let v = r
                .attribute(a)
                .ok_or_else(|| format!("{name}: resolution has no {a}"))?;
            match v.trim().parse::<u32>() {
                Ok(n) if n > 0 && n < (1 << 31) => Ok(n),
                _ => Err(format!(
                    "{name}: resolution {a}={v:?}, want a positive integer"
                )),
            }
        };
        Ok((dim("width")?, dim("height")?))
    };
    let number = |n: Node, what: &str| -> std::result::Result<f64, String> {
        numbers(n.text().unwrap_or(""), 1)
            .map(|v| v[0])
            .map_err(|e| format!("{name}: {what} {e}"))
    };
    if let Some(cal) = child(node, "calibration") {
        let (width, height) = match child(cal, "resolution") {
            Some(_) => resolution(cal)?,
            None => resolution(node)?,
        };
        let get = |tag: &'static str| -> std::result::Result<Option<f64>, String> {
            child(cal, tag).map(|n| number(n, tag)).transpose()
        };
        let f = get("f")?.ok_or_else(|| format!("{name}: calibration has no <f>"))?;
        if f <= 0.0 {
            return Err(format!("{name}: calibration f is {f}, want > 0"));
        }
        let b1 = get("b1")?.unwrap_or(0.0);
        let z = |t| get(t).map(|v| v.unwrap_or(0.0));
        return Ok(Sensor {
            id,
            label,
            kind,
            calibrated: true,
            intrinsics: Intrinsics {
                width,
                height,
                fx: f + b1,
                fy: f,
                skew: get("b2")?.unwrap_or(0.0),
                cx: width as f64 / 2.0 + get("cx")?.unwrap_or(0.0),
                cy: height as f64 / 2.0 + get("cy")?.unwrap_or(0.0),
                k: [z("k1")?, z("k2")?, z("k3")?, z("k4")?],
                p: [z("p1")?, z("p2")?],
            },
        });
    }
    let (width, height) = resolution(node)?;
    let prop = |key: &str| -> std::result::Result<Option<f64>, String> {
        let Some(p) = children(node, "property").find(|p| p.attribute("name") == Some(key)) else {
            return Ok(None);
        };
        let v = p.attribute("value").unwrap_or("");
        match v.trim().parse::<f64>() {
            Ok(x) if x.is_finite() && x > 0.0 => Ok(Some(x)),
            _ => Err(format!(
                "{name}: property {key}={v:?}, want a positive number"
            )),
        }
    };
    let (Some(pw), Some(fl)) = (prop("pixel_width")?, prop("focal_length")?) else {
        return Err(format!(
            "{name}: neither a <calibration> nor pixel_width and focal_length"
        ));
    };
    let ph = prop("pixel_height")?.unwrap_or(pw);
    Ok(Sensor {
        id,
        label,
        kind,
        calibrated: false,
        intrinsics: Intrinsics {
            width,
            height,
            fx: fl / pw,
            fy: fl / ph,
            skew: 0.0,
            cx: width as f64 / 2.0,
            cy: height as f64 / 2.0,
            k: [0.0; 4],
            p: [0.0; 2],
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn doc(body: &str) -> String {
        format!(
            r#"<?xml version="1.0"?><document version="1.4.0"><chunk label="c">
            <sensors><sensor id="0" label="s" type="frame"><resolution width="400" height="300"/>
            <property name="pixel_width" value="0.01"/><property name="focal_length" value="5"/>
            </sensor></sensors>{body}</chunk></document>"#
        )
    }

    fn parse(text: &str) -> Result<CameraSet> {
        parse_cameras(Path::new("cameras.xml"), text)
    }

    const ID: &str = "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1";

    #[test]
    fn chunk_and_camera_compose_and_skips_are_counted() {
        // Chunk: rotate 90° about z, scale 2, translate (10, 20, 30); camera at (1, 0, 0).
        let text = doc(&format!(
            r#"<cameras>
              <camera id="0" label="a" sensor_id="0"><transform>1 0 0 1 0 1 0 0 0 0 1 0 0 0 0 1</transform></camera>
              <camera id="1" label="b" sensor_id="0"/>
              <camera id="2" label="c" sensor_id="0" enabled="false"><transform>{ID}</transform></camera>
              <camera id="3" label="d" sensor_id="0" master_id="0"/>
            </cameras>
            <reference>LOCAL_CS["Local Coordinates (m)",LOCAL_DATUM["Local Datum",0],UNIT["metre",1,AUTHORITY["EPSG","9001"]]]</reference>
            <transform><rotation>0 -1 0 1 0 0 0 0 1</rotation><translation>10 20 30</translation><scale>2</scale></transform>"#
        ));
        let set = parse(&text).unwrap();
        assert_eq!(set.frame, WorldFrame::Local);
        assert_eq!(set.reference.as_ref().unwrap().epsg, None);
        assert_eq!(set.cameras.len(), 1);
        let c = &set.cameras[0];
        assert!(
            (c.centre - DVec3::new(10.0, 22.0, 30.0)).length() < 1e-12,
            "{}",
            c.centre
        );
        assert!((c.rotation * DVec3::X - DVec3::Y).length() < 1e-12);
        assert_eq!(c.intrinsics.fx, 500.0);
        assert_eq!((c.intrinsics.cx, c.intrinsics.cy), (200.0, 150.0));
        assert_eq!(set.skipped[&SkipReason::NotAligned], vec!["b"]);
        assert_eq!(set.skipped[&SkipReason::Disabled], vec!["c"]);
        assert_eq!(set.skipped[&SkipReason::SlaveWithoutPose], vec!["d"]);
        assert_eq!(set.skipped_count(), 3);
    }

    #[test]
    fn bad_input_is_one_line_naming_the_element() {
        let cam = |tf: &str| {
            doc(&format!(
                r#"<cameras><camera id="3" label="IMG_12" sensor_id="0"><transform>{tf}</transform></camera></cameras>"#
            ))
        };
        let e = parse(&cam("1 0 0 0 0 1 0 0 0 0 1 0 0 0 0"))
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "cameras.xml: camera \"IMG_12\" (id 3): transform has 15 numbers, want 16"
        );
        let e = parse(&cam("1 0 0 0 0 NaN 0 0 0 0 1 0 0 0 0 1"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("transform holds NaN"), "{e}");
        let e = parse(&cam("1 0 0 0 0 1 0 0 0 0 0 0 0 0 0 1"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("pose is singular"), "{e}");
        let e = parse(&cam("1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1 0"))
            .unwrap_err()
            .to_string();
        assert!(e.ends_with("transform has 17 numbers, want 16"), "{e}");
        let missing = doc(&format!(
            r#"<cameras><camera id="3" label="IMG_12" sensor_id="7"><transform>{ID}</transform></camera></cameras>"#
        ));
        let e = parse(&missing).unwrap_err().to_string();
        assert_eq!(
            e,
            "cameras.xml: camera \"IMG_12\" (id 3): sensor 7 is not in <sensors>"
        );
        let e = parse(&doc(
            r#"<transform><rotation>1 0 0 0 1 0 0 0 1</rotation><scale>inf</scale></transform>"#,
        ))
        .unwrap_err()
        .to_string();
        assert_eq!(
            e,
            "cameras.xml: chunk \"c\": transform: scale holds inf, want finite numbers"
        );
        let e = parse(&doc(
            r#"<transform><rotation>1 0 0 0 1 0 0 0 2</rotation></transform>"#,
        ))
        .unwrap_err()
        .to_string();
        assert!(e.contains("rotation is not a rotation"), "{e}");
        let e = parse("<document version=\"3.1.0\"/>")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("cameras.xml: document version 3.1.0: unsupported"),
            "{e}"
        );
        assert!(!e.contains('\n'));
    }

    #[test]
    fn an_ecef_camera_in_utm_keeps_its_place_and_turns_by_the_convergence() {
        use crate::import::crs::{enu_rotation, geodetic_to_ecef};
        // A nadir camera at 3° east of zone 10's central meridian, 45° N, its image's top
        // to true north.
        let g = DVec3::new(-120.0, 45.0, 50.0);
        let ecef = geodetic_to_ecef(g);
        let north_up = DMat3::from_cols(DVec3::X, -DVec3::Y, -DVec3::Z);
        let cam = Camera {
            id: 0,
            label: "a".into(),
            sensor_id: 0,
            centre: ecef,
            rotation: enu_rotation(g.x, g.y).transpose() * north_up,
            intrinsics: Intrinsics {
                width: 4,
                height: 4,
                fx: 1.0,
                fy: 1.0,
                skew: 0.0,
                cx: 2.0,
                cy: 2.0,
                k: [0.0; 4],
                p: [0.0; 2],
            },
        };
        let utm = Crs::Utm {
            zone: 10,
            north: true,
        };
        let (p, r) = cam.in_crs(&WorldFrame::Ecef, utm).unwrap();
        assert_eq!(p, utm.from_ecef(ecef).unwrap());
        assert!((p.z - 50.0).abs() < 1e-6);
        // Grid north lies 2.12° east of true north here, so true north is at grid bearing
        // −2.12°: the image's top, seen on the grid.
        let top = r * -DVec3::Y;
        let bearing = top.x.atan2(top.y).to_degrees();
        assert!((bearing + 2.1215).abs() < 0.01, "{bearing}");
        assert!((r * DVec3::Z - -DVec3::Z).length() < 1e-9);
        let e = cam
            .in_crs(&WorldFrame::Unknown, utm)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no <reference> CRS"), "{e}");
        assert!(cam.in_crs(&WorldFrame::Local, utm).is_err());
    }

    #[test]
    fn wkt_kinds_and_epsg() {
        let wgs = r#"GEOGCS["WGS 84",DATUM["World Geodetic System 1984",SPHEROID["WGS 84",6378137,298.257223563,AUTHORITY["EPSG","7030"]],AUTHORITY["EPSG","6326"]],PRIMEM["Greenwich",0,AUTHORITY["EPSG","8901"]],UNIT["degree",0.01745329251994328,AUTHORITY["EPSG","9102"]],AUTHORITY["EPSG","4326"]]"#;
        assert_eq!(outer_epsg(wgs), Some(4326));
        assert_eq!(classify_wkt(wgs), Some(WorldFrame::Ecef));
        assert_eq!(classify_wkt("PROJCRS[\"x\"]"), Some(WorldFrame::Ecef));
        assert_eq!(classify_wkt("VERTCS[\"x\"]"), None);
    }
}
