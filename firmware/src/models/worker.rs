//! Model actions off the loop: a worker thread runs the check's child process and the
//! store's disk writes, so the program keeps its heartbeat and setpoint rates meanwhile.

use std::sync::{Arc, Mutex, mpsc};
use std::time::Duration;

use hestia_mavlink::ground::ModelAction;

use super::check;
use super::store::{ModelStore, Step};
use super::{ActiveModel, ModelDone};
use crate::config::CheckLimits;
use crate::config::Config;

/// Model actions run here, on a worker thread, so the loop keeps its heartbeat and
/// setpoint rates while a child process checks a model and the store writes it.
#[derive(Debug)]
pub struct ModelWorker {
    store: Result<Arc<Mutex<ModelStore>>, String>,
    limits: CheckLimits,
    running: Option<mpsc::Receiver<ModelDone>>,
}

impl ModelWorker {
    /// Opens the store named by the config (a store that cannot open is logged: model
    /// actions are then refused with the reason).
    pub fn open(cfg: &Config) -> Self {
        let dir = &cfg.service.state_directory;
        let store = ModelStore::open(dir)
            .map(|s| Arc::new(Mutex::new(s)))
            .map_err(|e| format!("model store {} unavailable: {e}", dir.display()));
        match &store {
            Ok(_) => log::info!("model store at {}", dir.display()),
            Err(e) => log::error!("{e}: flashing models is refused"),
        }
        Self {
            store,
            limits: cfg.service.check,
            running: None,
        }
    }

    /// The uploads directory (the FTP root), when the store opened.
    pub fn uploads(&self) -> Option<std::path::PathBuf> {
        let store = self.store.as_ref().ok()?;
        Some(store.lock().ok()?.uploads().to_path_buf())
    }

    /// The active model, if the store has one.
    pub fn active(&self) -> Option<ActiveModel> {
        let store = self.store.as_ref().ok()?;
        store.lock().ok()?.active().cloned()
    }

    /// Starts `action` on a worker thread.
    pub fn start(&mut self, action: ModelAction) {
        let (tx, rx) = mpsc::channel();
        let store = self.store.clone();
        let limits = self.limits;
        std::thread::spawn(move || {
            // The check's child process inherits this thread's priority.
            crate::priority::lower_this_thread("model");
            let result = match store {
                Ok(store) => run_model_action(&store, action, limits),
                Err(e) => Err(e),
            };
            let _ = tx.send(ModelDone { action, result });
        });
        self.running = Some(rx);
    }

    /// The finished action, once.
    pub fn poll(&mut self) -> Option<ModelDone> {
        let done = match self.running.as_ref()?.try_recv() {
            Ok(done) => done,
            Err(mpsc::TryRecvError::Empty) => return None,
            Err(mpsc::TryRecvError::Disconnected) => ModelDone {
                action: ModelAction::Status,
                result: Err("model worker died".into()),
            },
        };
        self.running = None;
        Some(done)
    }
}

/// One action against the store (on the worker thread).
fn run_model_action(
    store: &Mutex<ModelStore>,
    action: ModelAction,
    limits: CheckLimits,
) -> Result<ActiveModel, String> {
    let mut store = store
        .lock()
        .map_err(|_| "model store poisoned".to_string())?;
    match action {
        ModelAction::Activate { crc32 } => {
            let exe = std::env::current_exe().map_err(|e| format!("own executable: {e}"))?;
            store.activate(
                crc32,
                |path| check::in_child(&exe, path, limits),
                pause_for_tests,
            )
        }
        ModelAction::Rollback => store.rollback(),
        ModelAction::Status => store
            .active()
            .cloned()
            .ok_or_else(|| "no model activated: the configured one flies".into()),
    }
}

/// Test hook: with `HESTIA_PAUSE_ACTIVATION_AT` naming a step (`Copy`, `Check`, `Place`,
/// `Commit`), the activation stops there for a minute so a test can kill the program at
/// exactly that point.
fn pause_for_tests(step: Step) {
    if std::env::var("HESTIA_PAUSE_ACTIVATION_AT").is_ok_and(|s| s == format!("{step:?}")) {
        log::warn!("activation paused at {step:?} (HESTIA_PAUSE_ACTIVATION_AT)");
        std::thread::sleep(Duration::from_secs(60));
    }
}
