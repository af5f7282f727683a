//! The page's files, embedded in the binary so the page needs no build step, no install
//! and no network: plain HTML, CSS and JavaScript from `assets/label/`.

const INDEX: &str = include_str!("../../assets/label/index.html");
const APP: &str = include_str!("../../assets/label/app.js");
const STYLE: &str = include_str!("../../assets/label/style.css");

/// The asset named `name` and its content type.
pub fn get(name: &str) -> Option<(&'static str, &'static str)> {
    match name {
        "index.html" => Some((INDEX, "text/html; charset=utf-8")),
        "app.js" => Some((APP, "text/javascript; charset=utf-8")),
        "style.css" => Some((STYLE, "text/css; charset=utf-8")),
        _ => None,
    }
}
