//! Opening tractograms in the background: reading, then compressing into fiblets (any format
//! but `.fiblet`, which is used as stored), with progress the window shows while it stays
//! responsive.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{channel, Receiver, TryRecvError};
use std::sync::{Arc, Mutex};

pub use fiblet_format::open::Fiblets;
use fiblet_format::Tractogram;
use fiblet_gpu::encode::{encode_chunk, EncodeError, GpuEncoder};
use fiblet_gpu::Context;

/// A tractogram read and compressed, ready to upload.
pub struct Loaded {
    pub name: String,
    pub path: Option<PathBuf>,
    pub host: Tractogram,
    pub fiblets: Fiblets,
    /// Seconds spent reading and compressing.
    pub seconds: f64,
}

/// A tractogram being opened on its own thread.
pub struct Job {
    pub name: String,
    stage: Arc<Mutex<String>>,
    done: Arc<AtomicU64>,
    total: Arc<AtomicU64>,
    result: Receiver<Result<Loaded, String>>,
}

/// What a job has come to.
pub enum Poll {
    Working {
        stage: String,
        fraction: Option<f32>,
    },
    Done(Box<Loaded>),
    Failed(String),
}

impl Job {
    /// Opens `path` (None: the built-in synthetic tractogram) on a new thread; with `gpu`,
    /// the device's code search compresses it (the same bytes as the CPU's).
    pub fn spawn(path: Option<PathBuf>, gpu: Option<Arc<Context>>) -> Job {
        let name = match &path {
            Some(p) => p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| p.display().to_string()),
            None => "synthetic demo".to_string(),
        };
        let stage = Arc::new(Mutex::new("reading".to_string()));
        let done = Arc::new(AtomicU64::new(0));
        let total = Arc::new(AtomicU64::new(0));
        let (tx, rx) = channel();
        let (s, d, t, n) = (stage.clone(), done.clone(), total.clone(), name.clone());
        std::thread::spawn(move || {
            let start = std::time::Instant::now();
            let result =
                load(path.as_deref(), gpu.as_ref(), &s, &d, &t).map(|(host, fiblets)| Loaded {
                    name: n,
                    path,
                    host,
                    fiblets,
                    seconds: start.elapsed().as_secs_f64(),
                });
            // the window may have closed meanwhile: nobody to tell
            let _ = tx.send(result);
        });
        Job {
            name,
            stage,
            done,
            total,
            result: rx,
        }
    }

    pub fn poll(&self) -> Poll {
        match self.result.try_recv() {
            Ok(Ok(l)) => Poll::Done(Box::new(l)),
            Ok(Err(e)) => Poll::Failed(e),
            Err(TryRecvError::Disconnected) => {
                Poll::Failed(format!("{}: the loading thread stopped", self.name))
            }
            Err(TryRecvError::Empty) => {
                let total = self.total.load(Ordering::Relaxed);
                let done = self.done.load(Ordering::Relaxed);
                Poll::Working {
                    stage: self.stage.lock().map(|s| s.clone()).unwrap_or_default(),
                    fraction: (total > 0).then(|| done as f32 / total as f32),
                }
            }
        }
    }
}

/// Whether compressing on `ctx`'s device beats the CPU: a real GPU with 64-bit floats (on
/// lavapipe the search runs 3–5× slower than the CPU encoder, BENCHMARKS.md), as `convert`
/// decides.
pub fn gpu_encodes(ctx: &Context) -> bool {
    ctx.info.shader_float64 && fiblet_gpu::map::device_type_rank(ctx.info.device_type) <= 2
}

fn load(
    path: Option<&Path>,
    gpu: Option<&Arc<Context>>,
    stage: &Mutex<String>,
    done: &AtomicU64,
    total: &AtomicU64,
) -> Result<(Tractogram, Fiblets), String> {
    let set_stage = |s: &str| {
        if let Ok(mut g) = stage.lock() {
            *g = s.to_string();
        }
    };
    let host = match path {
        None => {
            set_stage("generating the synthetic tractogram");
            let demo = fiblet_synth::default_demo();
            let mut t = Tractogram::new();
            t.points = demo.points;
            t.offsets = demo.offsets;
            t
        }
        Some(p) => {
            let opened = fiblet_format::open::open(p).map_err(|e| e.to_string())?;
            if let Some(file) = opened.fiblet {
                return Ok((opened.tractogram, Fiblets::File(Box::new(file))));
            }
            opened.tractogram
        }
    };
    if host.offsets.len() < 2 {
        return Err(format!(
            "{}: no streamlines to draw",
            path.map_or("the tractogram".into(), |p| p.display().to_string())
        ));
    }
    set_stage(if gpu.is_some() {
        "compressing into fiblets on the GPU"
    } else {
        "compressing into fiblets"
    });
    total.store(host.points.len() as u64, Ordering::Relaxed);
    // irregular steps are drawn with their larger error rather than refused, as render does;
    // the built-in tractogram (constant step, bounded turns by construction) in the paper's
    // mode, which encodes it in a fraction of a second where best mode takes half a minute
    let base = match path {
        None => fiblet_codec::EncodeParams::paper(),
        Some(_) => fiblet_codec::EncodeParams::default(),
    };
    let params = fiblet_codec::EncodeParams {
        irregular: fiblet_codec::Irregular::Encode,
        ..base
    };
    let name = |e: String| match path {
        Some(p) => format!("{}: {e}", p.display()),
        None => e,
    };
    let mut search: Option<GpuEncoder> = None;
    let encoded = fiblet_format::open::encode_chunked_with(
        &host.points,
        &host.offsets,
        &params,
        fiblet_format::open::ENCODE_CHUNK_POINTS / 4,
        |n| done.store(n, Ordering::Relaxed),
        |enc, p, o, first| -> Result<fiblet_codec::EncodedChunk, EncodeError> {
            if let (Some(ctx), None) = (gpu, &search) {
                // a stream the GPU search cannot run (a wide beam) falls back to the CPU
                if let Ok(tables) = enc.offload_tables() {
                    search = Some(GpuEncoder::new(ctx, tables)?);
                }
            }
            match &search {
                Some(g) => Ok(encode_chunk(enc, g, p, o, first)?.0),
                None => Ok(enc.encode_fibers(p, o, first)?),
            }
        },
    )
    .map_err(|e| name(e.to_string()))?;
    Ok((host, Fiblets::Encoded(Box::new(encoded))))
}
