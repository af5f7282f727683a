//! TagLab rasterization against GDAL's `gdal_rasterize`: a project of star-shaped regions
//! with holes, overlapping, burnt by GDAL from the same polygons (pixel centres inside,
//! later features over earlier), at the map's resolution and at half of it.

use super::gdal;
use reefscout::import::taglab::{rasterize, read_project, Layout};

/// Writes `project.json` (TagLab's region-list layout with `[x, y]` contours),
/// `regions.geojson` (the same polygons) and GDAL's rasters `full.u16` and `half.u16`, and
/// `project-delta.json`: TagLab's newer layout, delta-coded, of the polygons rounded to
/// tenths, with those tenths in `tenths.json`. The `[x, y]` coordinates are tenths (never
/// whole or half) plus a jitter of a few thousandths, so no pixel centre of either raster
/// lies on an edge: ties, where the two rasterizers' rules may differ, do not arise.
const MAKE: &str = r#"
import sys, json, math, random, subprocess
import numpy as np
from osgeo import gdal
gdal.UseExceptions()
d = sys.argv[1]
W, H = 240, 180
rng = random.Random(7)
def coord(v):
    t = math.floor(v * 10)
    if t % 5 == 0: t += 1
    return t / 10
def star(cx, cy, r0, r1, n):
    pts = []
    for k in range(n):
        a = 2 * math.pi * k / n
        r = rng.uniform(r0, r1)
        pts.append([coord(cx + r * math.cos(a)), coord(cy + r * math.sin(a))])
    return pts
jitter = lambda pts: [[x + 0.00137 * (1 + k * 7 % 13), y + 0.00071 * (1 + k * 5 % 11)] for k, (x, y) in enumerate(pts)]
classes = ['Acropora', 'Pocillopora', 'Sea Star']
regions, feats, tenths = [], [], []
for i in range(14):
    cx, cy = rng.uniform(-10, W + 10), rng.uniform(-10, H + 10)
    outer0 = star(cx, cy, 12, 40, rng.randint(5, 40))
    holes0 = [star(cx, cy, 2, 9, rng.randint(4, 12))] if i % 3 else []
    tenths.append([outer0] + holes0)
    outer, holes = jitter(outer0), [jitter(h) for h in holes0]
    cls = classes[i % 3] if i % 7 else 'Empty'
    regions.append({'id': i + 1, 'class name': cls, 'contour': outer, 'inner contours': holes,
                    'bbox': [0, 0, 0, 0], 'centroid': [cx, cy], 'area': 0, 'perimeter': 0, 'note': ''})
    ring = lambda pts: [[p[0] + 0.5, -(p[1] + 0.5)] for p in pts + pts[:1]]
    feats.append({'type': 'Feature', 'properties': {'cls': classes.index(cls) + 1 if cls != 'Empty' else 0},
                  'geometry': {'type': 'Polygon', 'coordinates': [ring(outer)] + [ring(h) for h in holes]}})
labels = {c: {'id': c, 'name': c, 'fill': [40 * k, 100, 200], 'border': [200, 200, 200], 'visible': True}
          for k, c in enumerate(classes + ['Empty'])}
proj = {'filename': 'x.json', 'labels': labels, 'images': [
    {'id': 'Map 1', 'name': 'reef', 'acquisition_date': '2024-03-01', 'width': W, 'height': H,
     'channels': [], 'annotations': regions}]}
json.dump(proj, open(d + '/project.json', 'w'))
def delta(pts):
    out, px, py = [], 0, 0
    for x, y in pts:
        X, Y = round(x * 10), round(y * 10)
        out += [X - px, Y - py]; px, py = X, Y
    return ' '.join(map(str, out))
for r, t in zip(regions, tenths):
    r['contour'] = delta(t[0]); r['inner contours'] = [delta(h) for h in t[1:]]
json.dump(tenths, open(d + '/tenths.json', 'w'))
proj['images'][0]['annotations'] = {'regions': regions, 'points': []}
json.dump(proj, open(d + '/project-delta.json', 'w'))
json.dump({'type': 'FeatureCollection', 'features': feats}, open(d + '/regions.geojson', 'w'))
for name, w, h in [('full', W, H), ('half', W // 2, H // 2)]:
    subprocess.check_call(['gdal_rasterize', '-q', '-a', 'cls', '-ot', 'UInt16', '-init', '0',
        '-te', '0', str(-H), str(W), '0', '-ts', str(w), str(h), d + '/regions.geojson', d + '/' + name + '.tif'])
    gdal.Open(d + '/' + name + '.tif').ReadAsArray().astype('<u2').tofile(d + '/' + name + '.u16')
"#;

#[test]
fn regions_rasterize_as_gdal_rasterize_burns_them() {
    if !gdal::have(&["gdal_rasterize"], true) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    gdal::python(MAKE, &[dir.path()]);
    let classes: Vec<String> = ["Acropora", "Pocillopora", "Sea Star"]
        .map(String::from)
        .to_vec();
    // The delta code decodes to the tenths it was made from.
    let delta = dir.path().join("project-delta.json");
    let project = read_project(&delta).unwrap();
    assert_eq!(project.layout, Layout::MapsWithRegionsAndPoints);
    let tenths: Vec<Vec<Vec<[f64; 2]>>> =
        serde_json::from_slice(&std::fs::read(dir.path().join("tenths.json")).unwrap()).unwrap();
    let map = project.map(&delta, None).unwrap();
    assert_eq!(map.regions.len(), tenths.len());
    for (r, t) in map.regions.iter().zip(&tenths) {
        let rings: Vec<&Vec<[f64; 2]>> = std::iter::once(&r.outer).chain(&r.holes).collect();
        assert_eq!(rings.len(), t.len());
        for (a, b) in rings.iter().zip(t) {
            assert_eq!(a.len(), b.len());
            for (p, q) in a.iter().zip(b) {
                assert!(
                    (p[0] - q[0]).abs() < 1e-9 && (p[1] - q[1]).abs() < 1e-9,
                    "{p:?} vs {q:?}"
                );
            }
        }
    }
    {
        let path = dir.path().join("project.json");
        let project = read_project(&path).unwrap();
        assert_eq!(project.layout, Layout::MapsWithRegionLists);
        assert_eq!(project.labels.len(), 4);
        let map = project.map(&path, None).unwrap();
        assert_eq!(map.regions.len(), 14);
        for (name, w, h, band) in [("full", 240u32, 180u32, 7u32), ("half", 120, 90, 90)] {
            let bytes = std::fs::read(dir.path().join(format!("{name}.u16"))).unwrap();
            let want: Vec<u16> = bytes
                .chunks_exact(2)
                .map(|b| u16::from_le_bytes([b[0], b[1]]))
                .collect();
            let mut mine = vec![u16::MAX; (w * h) as usize];
            rasterize(&path, map, &classes, (w, h), band, &mut |r0, b| {
                let at = (r0 * w) as usize;
                mine[at..at + b.len()].copy_from_slice(b);
                Ok(())
            })
            .unwrap();
            let differ = mine.iter().zip(&want).filter(|(a, b)| a != b).count();
            let painted = want.iter().filter(|v| **v != 0).count();
            assert!(
                painted > (w * h) as usize / 5,
                "{name}: only {painted} painted"
            );
            for k in 1..=3u16 {
                assert!(want.contains(&k), "{name}: class {k} absent");
            }
            assert_eq!(
                differ,
                0,
                "{name}: {differ} of {} pixels differ from gdal_rasterize",
                w * h
            );
        }
    }
}
