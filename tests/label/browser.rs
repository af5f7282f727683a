//! The label page in a real browser: headless Debian Chromium driven over the DevTools
//! protocol (chromiumoxide). It opens the page, picks an image, clicks three patches and
//! drags over a fourth area, waits for the overlay and the site map, saves with `s`, and
//! checks the saved file and the overlay's pixels; then `u` and the arrow keys. A
//! screenshot goes to `$CARGO_TARGET_TMPDIR/label/page.png` (and a 720-px copy beside it). Without Chromium the test is
//! skipped, except under `CI`, where it fails (`tools/setup.sh` installs it).

use super::{covered_patches, load_state, make_site, species_and_image, start};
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
use std::path::PathBuf;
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

#[test]
fn label_page_in_headless_chromium_clicks_drags_and_saves() {
    if !std::path::Path::new(CHROMIUM).exists() {
        assert!(
            std::env::var_os("CI").is_none(),
            "{CHROMIUM} is missing; tools/setup.sh installs Debian's chromium"
        );
        eprintln!("skipping: {CHROMIUM} is missing (tools/setup.sh installs it)");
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
    rt.block_on(async {
        let config = BrowserConfig::builder()
            .chrome_executable(CHROMIUM)
            .no_sandbox()
            .user_data_dir(&profile)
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
        let (mut browser, mut handler) = Browser::launch(config).await.expect("launch chromium");
        let events = tokio::spawn(async move { while handler.next().await.is_some() {} });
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
        // Pick the image from the browser.
        page.find_element(format!("#thumbs li[data-index=\"{image}\"]"))
            .await
            .expect("the image's thumbnail")
            .click()
            .await
            .unwrap();
        wait_for(
            &page,
            &format!("label.image === {image} && label.imageLoaded"),
        )
        .await;
        let before = overlay_pixels(&page, &[clicks.clone(), drag.clone()].concat()).await;
        let rect = eval(
            &page,
            "(() => { const r = document.getElementById('overlay').getBoundingClientRect(); \
             return [r.left, r.top, r.width, r.height]; })()",
        )
        .await;
        let r: Vec<f64> = serde_json::from_value(rect).unwrap();
        let at = |p: usize| Point {
            x: r[0] + ((p % n) as f64 + 0.5) * r[2] / n as f64,
            y: r[1] + ((p / n) as f64 + 0.5) * r[3] / n as f64,
        };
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
        assert_eq!(cells.len(), state.site.grid.cells());
        assert!(
            cells.iter().sum::<u32>() > 0,
            "the site map shows no target"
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
        let patches: Vec<usize> = serde_json::from_value(file["patches"].clone()).unwrap();
        assert_eq!(patches, expected, "the saved file's patches");
        let command = eval(&page, "document.getElementById('command').textContent").await;
        assert!(
            command
                .as_str()
                .unwrap()
                .starts_with("reefscout simulate --site "),
            "{command}"
        );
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
    });
    server.stop().unwrap();
}
