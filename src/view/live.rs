//! `train --view`: the viewer while training runs. Between steps the
//! training loop offers its trainer; when a page has asked for anything in
//! the last few seconds, and the last hand-over is far enough back, the
//! model's parameters are copied to the host and sent to the server thread,
//! which rebuilds its model before its next frame. Copies are spaced so
//! that they take at most `MAX_SHARE` of training time.
use super::{Live, Scene, ViewError, ViewServer};
use crate::camera::Camera;
use crate::gpu::Context;
use crate::model::ModelSnapshot;
use crate::train::Session;
use std::net::IpAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::Sender;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The most of training time the hand-overs may take.
const MAX_SHARE: f64 = 0.02;
/// Hand-overs at most this often, however cheap.
const MIN_INTERVAL: Duration = Duration::from_secs(2);
/// A page that asked for nothing for this long is not watching.
const WATCHING: Duration = Duration::from_secs(10);

/// When the server last had a request (shared by its thread and the trainer).
#[derive(Clone)]
pub struct Watched {
    start: Instant,
    last_ms: Arc<AtomicU64>,
}

impl Default for Watched {
    fn default() -> Self {
        Self {
            start: Instant::now(),
            last_ms: Arc::new(AtomicU64::new(u64::MAX)),
        }
    }
}

impl Watched {
    pub fn now(&self) {
        let ms = self.start.elapsed().as_millis() as u64;
        self.last_ms.store(ms, Ordering::Relaxed);
    }

    fn recently(&self) -> bool {
        let last = self.last_ms.load(Ordering::Relaxed);
        last != u64::MAX
            && self.start.elapsed().as_millis() as u64 - last < WATCHING.as_millis() as u64
    }
}

/// The trainer's side of `train --view`.
pub struct LiveView {
    server: ViewServer,
    updates: Sender<ModelSnapshot>,
    next: Instant,
}

/// What the live scene starts from.
pub struct LiveScene {
    pub name: String,
    /// One per training pose (`data::pose_cameras`).
    pub cameras: Vec<Camera>,
    pub times: Vec<f64>,
    pub orbit: ([f64; 3], [f64; 3]),
    pub background: [f32; 3],
    pub log: PathBuf,
}

impl LiveView {
    /// Serves `first` (the trainer's model now) and what `offer` hands over.
    pub fn start(
        ctx: &Context,
        scene: LiveScene,
        first: ModelSnapshot,
        bind: IpAddr,
        port: u16,
    ) -> Result<Self, ViewError> {
        let (updates, received) = std::sync::mpsc::channel();
        let ctx = ctx.clone();
        let server = ViewServer::start(
            move || {
                let model = first.model(&ctx, scene.background)?;
                let mut view = Scene::new(
                    &ctx,
                    model,
                    scene.cameras,
                    scene.times,
                    scene.orbit,
                    scene.name,
                );
                view.live = Some(Live {
                    updates: received,
                    log: scene.log,
                });
                Ok(view)
            },
            bind,
            port,
        )?;
        Ok(Self {
            server,
            updates,
            next: Instant::now(),
        })
    }

    pub fn addr(&self) -> std::net::SocketAddr {
        self.server.addr
    }

    /// Hands the session's model to the viewer when a page is watching and
    /// the last hand-over is far enough back.
    pub fn offer(&mut self, session: &Session) -> crate::gpu::Result<()> {
        let now = Instant::now();
        if now < self.next || !self.server.watched.recently() {
            return Ok(());
        }
        let snapshot = session.model_snapshot()?;
        let cost = now.elapsed();
        let _ = self.updates.send(snapshot);
        self.next = Instant::now() + MIN_INTERVAL.max(cost.mul_f64(1.0 / MAX_SHARE));
        Ok(())
    }

    pub fn stop(self) {
        self.server.stop();
    }
}
