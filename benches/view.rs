//! The viewer as its user meets it: time from a mouse move on the page to
//! the new frame shown, in headless Chromium (Debian's chromium and
//! chromium-driver) driven through WebDriver. `cargo bench --bench view`.
//!
//! For each model and frame size the page is loaded, then three drags of
//! 40 moves x 4 px, 25 ms apart (1 s each), turn the view. While the mouse
//! moves the page shows quarter-size previews: "input to preview" is the
//! time from the first mouse event a preview shows to the preview on the
//! page (it includes waiting for the frame in flight). When the mouse stops
//! the page waits 150 ms, then asks for the full frame: "rest to full" is
//! the time from the last mouse event to the full frame on the page.
//!
//! Models: ST2DGS_BENCH_VIEW_RUNS=run1,run2 (trained runs, seen from their
//! first training camera's pose, at t = 0.5), else random surfels at 10K
//! and 100K in a 2-unit cube seen from 4 units. Sizes: 400x400 and 800x800
//! (ST2DGS_BENCH_VIEW_SIZES=a,b), the square camera keeping the vertical
//! field of view.
#[path = "../tests/common/browser.rs"]
mod browser;
use browser::Browser;
use glam::DVec3;
use serde_json::{json, Value};
use st2dgs_vk::camera::Camera;
use st2dgs_vk::data;
use st2dgs_vk::gpu::{Context, ContextOptions};
use st2dgs_vk::model::Model;
use st2dgs_vk::rng::Pcg32;
use st2dgs_vk::run::OpenRun;
use st2dgs_vk::splat::{RandomSurfels, Surfels};
use st2dgs_vk::view::{Scene, ViewServer};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

const DRAGS: usize = 3;
const MOVES: usize = 40;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn quantile(mut v: Vec<f64>, q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// A model (built in the server's thread), where it is seen from, and what
/// the table calls it.
struct Subject {
    name: String,
    camera: Camera,
    orbit: ([f64; 3], [f64; 3]),
    model: Arc<dyn Fn(&Context) -> Model + Send + Sync>,
}

fn subjects() -> Vec<Subject> {
    if let Ok(runs) = std::env::var("ST2DGS_BENCH_VIEW_RUNS") {
        return runs
            .split(',')
            .map(|run| {
                let dir = PathBuf::from(run);
                let open = OpenRun::open(&dir, None).expect("the run");
                let views = open.training_views().expect("its training views");
                let saved = Arc::new(open.saved);
                Subject {
                    name: dir.file_name().unwrap().to_string_lossy().into_owned(),
                    camera: data::pose_cameras(&views)[0].clone(),
                    orbit: saved.orbit(),
                    model: Arc::new(move |ctx| saved.model(ctx).expect("its model")),
                }
            })
            .collect();
    }
    [10_000, 100_000]
        .map(|n| Subject {
            name: format!("random {}K", n / 1000),
            camera: Camera::look_at(
                DVec3::new(0.0, -4.0, 0.5),
                DVec3::ZERO,
                DVec3::Z,
                800,
                800,
                0.6,
            ),
            orbit: ([0.0; 3], [0.0, 0.0, 1.0]),
            model: Arc::new(move |ctx| {
                let spec = RandomSurfels {
                    scale: (0.004, 0.02),
                    ..Default::default()
                };
                let s = Surfels::random(&mut Pcg32::new(5), n, &spec);
                Model::new(ctx, &s, None, [0.0; 3]).unwrap()
            }),
        })
        .into_iter()
        .collect()
}

/// `c` as a `size` x `size` camera with the same pose and vertical field of view.
fn square(c: &Camera, size: u32) -> Camera {
    let f = c.fy * size as f64 / c.height as f64;
    Camera {
        width: size,
        height: size,
        fx: f,
        fy: f,
        cx: size as f64 / 2.0,
        cy: size as f64 / 2.0,
        world_to_camera: c.world_to_camera,
    }
}

/// One drag across the frame: `MOVES` small moves, then up.
fn drag(browser: &Browser, dx: i64) {
    let frame = browser.element("#frame");
    let mut actions = vec![
        json!({"type": "pointerMove", "duration": 0, "x": 0, "y": 0,
               "origin": {"element-6066-11e4-a52e-4f735466cecf": frame}}),
        json!({"type": "pointerDown", "button": 0}),
    ];
    for _ in 0..MOVES {
        actions.push(
            json!({"type": "pointerMove", "duration": 25, "origin": "pointer", "x": dx, "y": 0}),
        );
    }
    actions.push(json!({"type": "pointerUp", "button": 0}));
    browser.call(
        "POST",
        "/actions",
        Some(json!({"actions": [{"type": "pointer", "id": "mouse",
            "parameters": {"pointerType": "mouse"}, "actions": actions}]})),
    );
}

/// The page's record of the frames it showed.
fn shown(browser: &Browser) -> Vec<Value> {
    browser
        .script("return shownFrames;")
        .as_array()
        .unwrap()
        .clone()
}

fn main() {
    let ctx = Context::new(&ContextOptions::from_env()).expect("a Vulkan device");
    let sizes: Vec<u32> = std::env::var("ST2DGS_BENCH_VIEW_SIZES")
        .unwrap_or_else(|_| "400,800".into())
        .split(',')
        .map(|s| s.parse().expect("ST2DGS_BENCH_VIEW_SIZES: sizes in pixels"))
        .collect();
    println!("device: {} ({})", ctx.info().name, ctx.info().driver);
    println!(
        "{:<16} {:>8} {:>9} {:>9} {:>14} {:>12} {:>12} {:>13} {:>12}",
        "model",
        "surfels",
        "frame",
        "previews",
        "input→preview",
        "p90",
        "render",
        "rest→full",
        "render"
    );
    let profile = std::env::temp_dir().join(format!("st2dgs-bench-view-{}", std::process::id()));
    for subject in subjects() {
        for &size in &sizes {
            let camera = square(&subject.camera, size);
            let (c, make, orbit) = (ctx.clone(), subject.model.clone(), subject.orbit);
            let server = ViewServer::start(
                move || {
                    Ok(Scene::new(
                        &c,
                        make(&c),
                        vec![camera],
                        vec![0.5],
                        orbit,
                        "bench".into(),
                    ))
                },
                "127.0.0.1".parse().unwrap(),
                0,
            )
            .expect("the view server");
            let browser = Browser::start(&profile);
            browser.call(
                "POST",
                "/url",
                Some(json!({"url": format!("http://{}/", server.addr)})),
            );
            let mut count = browser.full_frame_after(0);
            let surfels = browser.script("return info.surfels;").as_u64().unwrap();
            browser.script("document.getElementById('time').value = 500; document.getElementById('time').oninput();");
            count = browser.full_frame_after(count);
            let before = shown(&browser).len();
            let (mut previews, mut preview_ms, mut rest, mut full_ms) =
                (vec![], vec![], vec![], vec![]);
            for k in 0..DRAGS {
                drag(&browser, if k % 2 == 0 { 4 } else { -4 });
                count = browser.full_frame_after(count);
            }
            std::thread::sleep(Duration::from_millis(200));
            if std::env::var("ST2DGS_BENCH_VIEW_DUMP").is_ok() {
                for f in &shown(&browser)[before..] {
                    println!("{f}");
                }
            }
            for f in &shown(&browser)[before..] {
                if f["full"].as_bool().unwrap() {
                    rest.push(f["sinceLast"].as_f64().unwrap());
                    full_ms.push(f["renderMs"].as_f64().unwrap());
                } else if let Some(l) = f["latency"].as_f64() {
                    previews.push(l);
                    preview_ms.push(f["renderMs"].as_f64().unwrap());
                }
            }
            println!(
                "{:<16} {:>8} {:>9} {:>9} {:>11.0} ms {:>9.0} ms {:>9.1} ms {:>10.0} ms {:>9.1} ms",
                subject.name,
                surfels,
                format!("{size}x{size}"),
                previews.len(),
                median(previews.clone()),
                quantile(previews, 0.9),
                median(preview_ms),
                median(rest),
                median(full_ms),
            );
            drop(browser);
            server.stop();
        }
    }
    let _ = std::fs::remove_dir_all(&profile);
}
