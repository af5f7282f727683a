//! The label page in a real browser: headless Debian Chromium driven over the DevTools
//! protocol (chromiumoxide). It opens the page, picks an image, clicks three patches and
//! drags over a fourth area, waits for the overlay and the site map, moves both σ sliders,
//! saves with `s`, and checks the saved file (patches, σ, file) and the overlay's pixels,
//! then runs the `simulate` command the page shows; then `u` and the arrow keys. A second
//! test opens a new survey (TIFF images, no ground truth). A
//! screenshot goes to `$CARGO_TARGET_TMPDIR/label/page.png` (and a 720-px copy beside it). Without Chromium the test is
//! skipped, except under `CI`, where it fails (`tools/setup.sh` installs it).

use super::{
    covered_patches, load_state, make_site, make_site_as, only_clicks_written, run_shown,
    species_and_image, start, tree, Variant, GRID,
};
use crate::common::tempdir;
use chromiumoxide::browser::{Browser, BrowserConfig};
use chromiumoxide::cdp::browser_protocol::input::{
    DispatchMouseEventParams, DispatchMouseEventType, MouseButton,
};
use chromiumoxide::cdp::browser_protocol::page::CaptureScreenshotFormat;
use chromiumoxide::handler::viewport::Viewport;
use chromiumoxide::layout::Point;
use chromiumoxide::page::{Page, ScreenshotParams};
use futures::StreamExt;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const CHROMIUM: &str = "/usr/bin/chromium";

async fn eval(page: &Page, js: &str) -> Value {
    page.evaluate(js)
        .await
        .unwrap_or_else(|e| panic!("evaluate {js}: {e}"))
        .into_value()
        .unwrap_or(Value::Null)
}

/// Polls `js` until it is `true`, for up to 30 s.
async fn wait_for(page: &Page, js: &str) {
    let start = Instant::now();
    while eval(page, js).await != Value::Bool(true) {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "timed out waiting for {js}; status: {}",
            eval(page, "document.getElementById('status').textContent").await
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

async fn mouse(page: &Page, kind: DispatchMouseEventType, p: Point) {
    let mut cmd = DispatchMouseEventParams::builder()
        .r#type(kind.clone())
        .x(p.x)
        .y(p.y)
        .button(MouseButton::Left)
        .click_count(1);
    if kind != DispatchMouseEventType::MouseReleased {
        cmd = cmd.buttons(1);
    }
    page.execute(cmd.build().unwrap()).await.unwrap();
}

/// The overlay canvas's RGBA at the centre of each patch.
async fn overlay_pixels(page: &Page, patches: &[usize]) -> Vec<Vec<u8>> {
    let js = format!(
        "(() => {{ const c = document.getElementById('overlay'); const g = c.getContext('2d'); \
         const n = label.site.grid_side; return {patches:?}.map(p => Array.from(g.getImageData(\
         Math.floor(((p % n) + 0.5) * c.width / n), Math.floor((Math.floor(p / n) + 0.5) * \
         c.height / n), 1, 1).data)); }})()"
    );
    serde_json::from_value(eval(page, &js).await).unwrap()
}

/// Whether Chromium is here; without it the tests skip, except under `CI`.
fn have_chromium() -> bool {
    if std::path::Path::new(CHROMIUM).exists() {
        return true;
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "{CHROMIUM} is missing; tools/setup.sh installs Debian's chromium"
    );
    eprintln!("skipping: {CHROMIUM} is missing (tools/setup.sh installs it)");
    false
}

/// Launches headless Chromium with its profile in `profile`; the handler task drives it.
async fn launch(profile: &Path) -> (Browser, tokio::task::JoinHandle<()>) {
    let config = BrowserConfig::builder()
        .chrome_executable(CHROMIUM)
        .no_sandbox()
        .user_data_dir(profile)
        .window_size(1280, 860)
        .viewport(Viewport {
            width: 1280,
            height: 860,
            device_scale_factor: Some(1.0),
            ..Viewport::default()
        })
        .args([
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
        ])
        .launch_timeout(Duration::from_secs(60))
        .build()
        .unwrap();
    let (browser, mut handler) = Browser::launch(config).await.expect("launch chromium");
    let events = tokio::spawn(async move { while handler.next().await.is_some() {} });
    (browser, events)
}

/// Picks image `image` from the browser and waits until it is shown.
async fn pick(page: &Page, image: usize) {
    page.find_element(format!("#thumbs li[data-index=\"{image}\"]"))
        .await
        .expect("the image's thumbnail")
        .click()
        .await
        .unwrap();
    wait_for(
        page,
        &format!("label.image === {image} && label.imageLoaded"),
    )
    .await;
}

/// The screen point at the centre of each patch of the overlay.
async fn patch_points(page: &Page, n: usize) -> impl Fn(usize) -> Point {
    let rect = eval(
        page,
        "(() => { const r = document.getElementById('overlay').getBoundingClientRect(); \
         return [r.left, r.top, r.width, r.height]; })()",
    )
    .await;
    let r: Vec<f64> = serde_json::from_value(rect).unwrap();
    move |p: usize| Point {
        x: r[0] + ((p % n) as f64 + 0.5) * r[2] / n as f64,
        y: r[1] + ((p / n) as f64 + 0.5) * r[3] / n as f64,
    }
}

/// Moves slider `id` to `value` as a person's drag ends (an `input` event), and waits for
/// the overlay and the site map of the new thresholds.
async fn slide(page: &Page, id: &str, value: f32) {
    eval(
        page,
        &format!(
            "(() => {{ const s = document.getElementById({id:?}); s.value = {value}; \
             s.dispatchEvent(new Event('input')); }})()"
        ),
    )
    .await;
    wait_for(
        page,
        "label.overlayVersion === label.editVersion && label.mapVersion === label.editVersion",
    )
    .await;
}

/// The survey command the page shows.
async fn shown(page: &Page) -> String {
    eval(page, "document.getElementById('command').textContent")
        .await
        .as_str()
        .unwrap()
        .to_string()
}

/// The site map's target and context detections summed over the cells.
async fn detections(page: &Page) -> (u64, u64) {
    let v = eval(
        page,
        "[label.cells.target.reduce((a, b) => a + b, 0), \
          label.cells.context.reduce((a, b) => a + b, 0)]",
    )
    .await;
    serde_json::from_value::<(u64, u64)>(v).unwrap()
}

#[test]
fn label_page_in_headless_chromium_clicks_drags_and_saves() {
    if !have_chromium() {
        return;
    }
    let tmp = tempdir();
    let dir = make_site(tmp.path());
    let state = load_state(&dir, None);
    let (species, image) = species_and_image(&state);
    let n = state.side;
    let clicks = covered_patches(&state, &species, image, 3);
    // A drag along three patches of one row, away from the clicks.
    let drag: Vec<usize> = (0..n)
        .map(|r| (r * n + 1..r * n + 4).collect::<Vec<_>>())
        .find(|row| row.iter().all(|p| !clicks.contains(p)))
        .unwrap();
    let server = start(state.clone());
    let url = server.url();
    let profile = tmp.path().join("chromium-profile");
    let shot_dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("label");
    std::fs::create_dir_all(&shot_dir).unwrap();

    let rt = reefscout::label::runtime().unwrap();
    let command = rt.block_on(async {
        let (mut browser, events) = launch(&profile).await;
        let page = browser.new_page(url.as_str()).await.expect("open the page");
        wait_for(&page, "!!(window.label && window.label.ready)").await;

        // Choose the species, then pick the image from the browser.
        eval(
            &page,
            &format!(
                "(() => {{ const s = document.getElementById('species'); s.value = {species:?}; \
                 s.dispatchEvent(new Event('change')); }})()"
            ),
        )
        .await;
        assert_eq!(
            eval(&page, "label.species").await,
            Value::from(species.as_str())
        );
        assert_eq!(
            eval(&page, "document.getElementById('sitemap').layout.panels").await,
            3
        );
        assert_eq!(
            eval(&page, "document.getElementById('legend-gt').hidden").await,
            false
        );
        pick(&page, image).await;
        let before = overlay_pixels(&page, &[clicks.clone(), drag.clone()].concat()).await;
        let at = patch_points(&page, n).await;
        for &p in &clicks {
            page.click(at(p)).await.unwrap();
        }
        mouse(&page, DispatchMouseEventType::MouseMoved, at(drag[0])).await;
        mouse(&page, DispatchMouseEventType::MousePressed, at(drag[0])).await;
        for &p in &drag[1..] {
            mouse(&page, DispatchMouseEventType::MouseMoved, at(p)).await;
        }
        mouse(&page, DispatchMouseEventType::MouseReleased, at(drag[2])).await;
        let expected: Vec<usize> = [clicks.clone(), drag.clone()].concat();
        let selection: Vec<usize> =
            serde_json::from_value(eval(&page, "label.selection").await).unwrap();
        assert_eq!(selection, expected, "the page's selection");
        wait_for(
            &page,
            "label.overlayVersion === label.editVersion && label.mapVersion === label.editVersion",
        )
        .await;
        let after = overlay_pixels(&page, &expected).await;
        for ((p, b), a) in expected.iter().zip(&before).zip(&after) {
            assert_ne!(a, b, "the overlay did not change at patch {p}");
            assert!(a[3] > 0, "patch {p} is transparent after scoring: {a:?}");
        }
        let cells: Vec<u32> =
            serde_json::from_value(eval(&page, "label.cells.target").await).unwrap();
        assert_eq!(cells.len(), state.dir.grid.cells());
        assert!(
            cells.iter().sum::<u32>() > 0,
            "the site map shows no target"
        );

        // Both sliders change the detections: a higher σ_target fewer target patches, a
        // higher σ_context fewer context patches.
        slide(&page, "sigma-target", 0.3).await;
        slide(&page, "sigma-context", 0.05).await;
        let (t_low, c_low) = detections(&page).await;
        slide(&page, "sigma-context", 0.6).await;
        let (_, c_high) = detections(&page).await;
        assert!(
            c_high < c_low,
            "σ_context 0.05 → 0.6: context {c_low} → {c_high}"
        );
        slide(&page, "sigma-target", 0.95).await;
        let (t_high, _) = detections(&page).await;
        assert!(
            t_high < t_low,
            "σ_target 0.3 → 0.95: target {t_low} → {t_high}"
        );
        slide(&page, "sigma-target", 0.45).await;
        slide(&page, "sigma-context", 0.2).await;
        assert_eq!(
            eval(
                &page,
                "[document.getElementById('sigma-target-value').textContent, \
                         document.getElementById('sigma-context-value').textContent]"
            )
            .await,
            serde_json::json!(["0.45", "0.20"])
        );

        // Save with the keyboard.
        page.find_element("body")
            .await
            .unwrap()
            .press_key("s")
            .await
            .unwrap();
        wait_for(&page, "label.saved !== null").await;
        let saved = dir.join("clicks").join(format!("{species}.json"));
        let file: Value = serde_json::from_slice(&std::fs::read(&saved).unwrap()).unwrap();
        assert_eq!(file["image"], Value::from(state.names[image].as_str()));
        assert_eq!(
            file["file"],
            Value::from(format!("images/{}", state.names[image]))
        );
        assert_eq!(file["sigma"], serde_json::json!([0.45, 0.2]));
        let patches: Vec<usize> = serde_json::from_value(file["patches"].clone()).unwrap();
        assert_eq!(patches, expected, "the saved file's patches");
        let command = shown(&page).await;
        assert!(
            command.starts_with("reefscout simulate --site ")
                && command.contains(" --sigma 0.45,0.2 "),
            "{command}"
        );
        // The page fills the window: picking an image scrolled its list, not the page.
        assert_eq!(eval(&page, "window.scrollY").await, 0, "the page scrolled");
        let png = page
            .screenshot(
                ScreenshotParams::builder()
                    .format(CaptureScreenshotFormat::Png)
                    .build(),
            )
            .await
            .expect("a screenshot");
        let shot = shot_dir.join("page.png");
        std::fs::write(&shot, &png).unwrap();
        let decoded = image::load_from_memory(&png).expect("the screenshot is a PNG");
        assert_eq!(decoded.width(), 1280);
        // A smaller copy, the size the README shows.
        decoded
            .resize(720, 720, image::imageops::FilterType::Triangle)
            .to_rgb8()
            .save(shot_dir.join("page-720.png"))
            .unwrap();

        // After the save the shown command follows the sliders.
        slide(&page, "sigma-context", 0.15).await;
        wait_for(
            &page,
            "document.getElementById('command').textContent.includes('--sigma 0.45,0.15 ')",
        )
        .await;
        assert_eq!(shown(&page).await, command.replace("0.45,0.2", "0.45,0.15"));
        slide(&page, "sigma-context", 0.2).await;
        wait_for(
            &page,
            "document.getElementById('command').textContent.includes('--sigma 0.45,0.2 ')",
        )
        .await;

        // `u` undoes the drag; the arrow keys step to the next image.
        page.find_element("body")
            .await
            .unwrap()
            .press_key("u")
            .await
            .unwrap();
        let selection: Vec<usize> =
            serde_json::from_value(eval(&page, "label.selection").await).unwrap();
        assert_eq!(selection, clicks, "undo after the drag");
        page.find_element("body")
            .await
            .unwrap()
            .press_key("ArrowRight")
            .await
            .unwrap();
        let next = (image + 1).min(state.names.len() - 1);
        wait_for(&page, &format!("label.image === {next}")).await;

        browser.close().await.unwrap();
        let _ = browser.wait().await;
        events.abort();
        command
    });
    server.stop().unwrap();
    // `simulate --exemplars` reads the saved file: the shown command runs.
    let out = tmp.path().join("simulated");
    let o = run_shown(&command, tmp.path(), Some(&out), "--trials 2 --backend cpu");
    assert!(
        o.status.success(),
        "{command}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let summary: Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(
        summary["runs"][0]["clicks"]["image"],
        Value::from(image),
        "{}",
        summary["runs"][0]["clicks"]
    );
}

/// A new survey in Chromium: TIFF images (which Chromium cannot show itself) load as the
/// page's images, thumbnails and orthomosaic; there is no ground-truth panel; clicks are
/// saved and the vehicle's `online` reads them; nothing but `clicks/` is written.
#[test]
fn label_page_in_headless_chromium_on_a_new_survey_with_tiff_images() {
    if !have_chromium() {
        return;
    }
    let tmp = tempdir();
    let dir = make_site_as(tmp.path(), Variant::NEW_SURVEY);
    let before = tree(&dir);
    let state = load_state(&dir, None);
    let n = state.side;
    let image = GRID + 1;
    let width = image::open(dir.join("images").join(&state.names[image]))
        .unwrap()
        .width();
    let server = start(state.clone());
    let url = server.url();
    let profile = tmp.path().join("chromium-profile");
    let rt = reefscout::label::runtime().unwrap();
    let command = rt.block_on(async {
        let (mut browser, events) = launch(&profile).await;
        let page = browser.new_page(url.as_str()).await.expect("open the page");
        wait_for(&page, "!!(window.label && window.label.ready)").await;
        assert_eq!(eval(&page, "label.site.gt").await, Value::Null);
        assert_eq!(eval(&page, "label.species").await, Value::from("target"));
        pick(&page, image).await;
        assert_eq!(
            eval(&page, "document.getElementById('photo').naturalWidth").await,
            Value::from(width),
            "the TIFF did not load as the page's image"
        );
        let thumb = format!("document.querySelector('#thumbs li[data-index=\"{image}\"] img')");
        wait_for(
            &page,
            &format!("{thumb}.complete && {thumb}.naturalWidth > 0"),
        )
        .await;
        wait_for(&page, "label.orthoSize !== null && label.orthoSize[0] > 0").await;
        assert_eq!(
            eval(&page, "document.getElementById('sitemap').layout.panels").await,
            2
        );
        assert_eq!(
            eval(&page, "document.getElementById('legend-gt').hidden").await,
            true
        );

        let at = patch_points(&page, n).await;
        let clicks = [n + 1, 2 * n + n / 2, (n - 2) * n + n - 2];
        for &p in &clicks {
            page.click(at(p)).await.unwrap();
        }
        wait_for(
            &page,
            "label.overlayVersion === label.editVersion && label.mapVersion === label.editVersion",
        )
        .await;
        let (t, _) = detections(&page).await;
        assert!(t > 0, "the site map shows no target");
        page.find_element("#save")
            .await
            .unwrap()
            .click()
            .await
            .unwrap();
        wait_for(&page, "label.saved !== null").await;
        let file: Value =
            serde_json::from_slice(&std::fs::read(dir.join("clicks/target.json")).unwrap())
                .unwrap();
        assert_eq!(file["patches"], serde_json::json!(clicks));
        assert_eq!(
            file["file"],
            Value::from(format!("images/{}", state.names[image]))
        );
        assert_eq!(file["sigma"], serde_json::json!([0.3, 0.1]));
        let command = eval(&page, "document.getElementById('command').textContent").await;
        browser.close().await.unwrap();
        let _ = browser.wait().await;
        events.abort();
        command.as_str().unwrap().to_string()
    });
    server.stop().unwrap();
    assert!(command.starts_with("reefscout online --site "), "{command}");
    let o = run_shown(&command, tmp.path(), None, "--backend cpu");
    assert!(
        o.status.success(),
        "{command}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    only_clicks_written(&dir, &before);
}
