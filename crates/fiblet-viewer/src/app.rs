//! The window: winit events, egui input, the camera, background loading and the frame loop.
//! Nothing is drawn while nothing changes (the loop waits for events; it wakes ten times a
//! second only while a file is being opened).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use fiblet_gpu::backend::Backend;
use fiblet_gpu::overlay::Overlay;
use fiblet_gpu::present::{self, Presented, Presenter, FRAMES_IN_FLIGHT};
use fiblet_gpu::{Context, ContextDesc, GpuError};
use winit::application::ApplicationHandler;
use winit::event::{ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoop};
use winit::keyboard::{Key, NamedKey};
use winit::raw_window_handle::HasDisplayHandle;
use winit::window::{Window, WindowId};

use crate::camera::{OrbitCamera, StandardView};
use crate::loading::{Job, Poll};
use crate::scene::View;
use crate::ui::{Action, UiState};
use crate::{ViewError, ViewOptions};

/// Everything on the device.
struct Gfx {
    presenter: Presenter,
    overlay: Overlay,
    view: View,
}

struct Drag {
    button: MouseButton,
    last: (f32, f32),
    moved: f32,
}

struct Turntable {
    dir: PathBuf,
    frames: u32,
    next: u32,
    size: (u32, u32),
    start: OrbitCamera,
}

struct App {
    options: ViewOptions,
    window: Option<Arc<Window>>,
    gfx: Option<Gfx>,
    egui: egui::Context,
    egui_state: Option<egui_winit::State>,
    camera: Option<OrbitCamera>,
    jobs: Vec<Job>,
    ui: UiState,
    drag: Option<Drag>,
    cursor: (f32, f32),
    /// The command line's screenshot, pick and exit are done.
    scripted: bool,
    /// Options of the command line not yet applied to the first tractogram.
    first_layer_pending: bool,
    turntable: Option<Turntable>,
    modifiers: winit::keyboard::ModifiersState,
    failure: Option<ViewError>,
    frames_shown: u64,
}

pub fn run(options: ViewOptions) -> Result<(), ViewError> {
    let event_loop = EventLoop::new().map_err(|e| ViewError::Window(e.to_string()))?;
    event_loop.set_control_flow(ControlFlow::Wait);
    let mut app = App {
        jobs: Vec::new(),
        window: None,
        gfx: None,
        egui: egui::Context::default(),
        egui_state: None,
        camera: None,
        ui: UiState::new(&options),
        drag: None,
        cursor: (0.0, 0.0),
        scripted: options.screenshot.is_none()
            && options.pick.is_none()
            && options.save_camera.is_none()
            && !options.exit,
        first_layer_pending: true,
        turntable: None,
        modifiers: Default::default(),
        failure: None,
        frames_shown: 0,
        options,
    };
    event_loop
        .run_app(&mut app)
        .map_err(|e| ViewError::Window(e.to_string()))?;
    // with FIBLET_VALIDATION=1 (the tests), any validation message fails the run
    if let Some(g) = app.gfx.take() {
        let ctx = g.view.ctx.clone();
        drop(g);
        if let Err(e) = ctx.check_validation() {
            app.failure.get_or_insert(e.into());
        }
    }
    match app.failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

fn open_gpu(window: &Arc<Window>, options: &ViewOptions) -> Result<Gfx, GpuError> {
    let display = window
        .display_handle()
        .map_err(|e| GpuError::Parameter(format!("display handle: {e}")))?
        .as_raw();
    let ctx = Context::new(&ContextDesc {
        device_name: options.device.clone(),
        validation: None,
        surface_extensions: present::surface_extensions(display)?,
    })?;
    let size = window.inner_size();
    let presenter = Presenter::new(&ctx, window.clone(), size.width, size.height)?;
    let overlay = Overlay::new(&ctx, presenter.format(), FRAMES_IN_FLIGHT)?;
    let backend = options
        .backend
        .unwrap_or_else(|| Backend::fastest_for(&ctx.info));
    let mut view = View::new(&ctx, backend, options.culling)?;
    view.set_cuts(options.cuts.clone())?;
    Ok(Gfx {
        presenter,
        overlay,
        view,
    })
}

impl App {
    fn fail(&mut self, event_loop: &ActiveEventLoop, e: ViewError) {
        self.failure = Some(e);
        event_loop.exit();
    }

    fn open(&mut self, path: Option<PathBuf>) {
        let gpu = self
            .gfx
            .as_ref()
            .map(|g| g.view.ctx.clone())
            .filter(|c| crate::loading::gpu_encodes(c));
        self.jobs.push(Job::spawn(path, gpu));
    }

    fn request_redraw(&self) {
        if let Some(w) = &self.window {
            w.request_redraw();
        }
    }

    fn size(&self) -> (u32, u32) {
        self.window.as_ref().map_or((0, 0), |w| {
            let s = w.inner_size();
            (s.width, s.height)
        })
    }

    /// Takes finished jobs into the view; a failure is a message in the window (and, for a
    /// scripted run, the exit status).
    fn poll_jobs(&mut self) {
        let Some(gfx) = self.gfx.as_mut() else { return };
        let mut still = Vec::new();
        for job in self.jobs.drain(..) {
            match job.poll() {
                Poll::Working { stage, fraction } => {
                    self.ui.progress.push((job.name.clone(), stage, fraction));
                    still.push(job);
                }
                Poll::Failed(message) => {
                    if !self.scripted {
                        self.failure
                            .get_or_insert(ViewError::Input(message.clone()));
                    }
                    self.ui.message(message);
                }
                Poll::Done(loaded) => {
                    let name = loaded.name.clone();
                    let seconds = loaded.seconds;
                    match gfx.view.add(*loaded) {
                        Ok(()) => {
                            let k = gfx.view.layers.len() - 1;
                            let layer = &mut gfx.view.layers[k];
                            layer.look = self.options.look.clone();
                            layer.filters = self.options.filters.clone();
                            if self.first_layer_pending {
                                self.first_layer_pending = false;
                                for &i in &self.options.select {
                                    if let Some(s) = layer.selected.get_mut(i as usize) {
                                        *s = true;
                                    }
                                }
                            }
                            if k > 0 {
                                // told apart from the first at a glance: a colour of its own
                                layer.look.shading = crate::scene::Shading::Solid;
                                layer.look.options.lighting = true;
                                layer.look.options.solid = crate::ui::layer_colour(k);
                            }
                            if let Err(e) = layer.refresh_states() {
                                self.ui.message(format!("{name}: {e}"));
                            }
                            self.ui.note(format!("{name}: opened in {seconds:.1} s"));
                        }
                        Err(e) => {
                            let message = format!("{name}: {e}");
                            if !self.scripted {
                                self.failure
                                    .get_or_insert(ViewError::Input(message.clone()));
                            }
                            self.ui.message(message);
                        }
                    }
                }
            }
        }
        self.jobs = still;
        if self.camera.is_none() {
            if let Some((lo, hi)) = gfx.view.bounds() {
                let o = &self.options;
                let mut cam = OrbitCamera::orbit(lo, hi, o.azimuth, o.elevation, o.zoom);
                cam.orthographic = o.orthographic;
                if let Some(path) = &o.camera {
                    match std::fs::read_to_string(path)
                        .map_err(|e| e.to_string())
                        .and_then(|t| cam.load_json(&t))
                    {
                        Ok(()) => {}
                        Err(e) => {
                            let message = format!("{}: {e}", path.display());
                            if !self.scripted {
                                self.failure
                                    .get_or_insert(ViewError::Input(message.clone()));
                            }
                            self.ui.message(message);
                        }
                    }
                }
                self.camera = Some(cam);
            }
        }
    }

    fn draw(&mut self, event_loop: &ActiveEventLoop) -> Result<(), ViewError> {
        self.ui.progress.clear();
        self.poll_jobs();
        let (Some(window), Some(state)) = (self.window.clone(), self.egui_state.as_mut()) else {
            return Ok(());
        };
        let Some(gfx) = self.gfx.as_mut() else {
            return Ok(());
        };
        let (w, h) = {
            let s = window.inner_size();
            (s.width, s.height)
        };
        let raw = state.take_egui_input(&window);
        let totals = gfx.view.totals();
        let vram = gfx.view.device_bytes();
        let mut actions = Vec::new();
        let mut output = self.egui.run_ui(raw, |ui| {
            self.ui.show(
                ui,
                &mut gfx.view,
                self.camera.as_mut(),
                totals,
                vram,
                &mut actions,
            );
        });
        state.handle_platform_output(&window, output.platform_output);
        let textures =
            crate::overlay_textures::Textures(std::mem::take(&mut output.textures_delta));
        let primitives = self.egui.tessellate(output.shapes, output.pixels_per_point);
        for a in actions {
            self.act(a);
        }
        let Some(gfx) = self.gfx.as_mut() else {
            return Ok(());
        };
        let camera = self.camera.map(|c| c.camera(w, h));
        gfx.presenter.wait_previous()?;
        gfx.view.collect_stats()?;
        gfx.overlay.update_textures(&textures.0)?;
        if let Some(c) = &camera {
            if w > 0 && h > 0 {
                gfx.view.prepare(c)?;
            }
        }
        let ctx = gfx.view.ctx.clone();
        let background = self.options.look.options.background;
        let Gfx {
            presenter,
            overlay,
            view,
        } = gfx;
        let ppp = output.pixels_per_point;
        let shown = presenter.present(
            w,
            h,
            |cmd, target| {
                let picture = match &camera {
                    Some(c) => view.record(cmd, c)?,
                    None => None,
                };
                match picture {
                    Some(img) => present::blit_to(
                        &ctx,
                        cmd,
                        img.raw,
                        fiblet_gpu::vk::ImageLayout::GENERAL,
                        w,
                        h,
                        target,
                    ),
                    None => present::clear(&ctx, cmd, target, background),
                }
                Ok(())
            },
            |cmd, target| overlay.record(cmd, target.extent, ppp, &primitives),
        )?;
        overlay.free_textures(&textures.0)?;
        if shown == Presented::Skipped && w > 0 && h > 0 {
            window.request_redraw();
        }
        if shown == Presented::Shown {
            self.frames_shown += 1;
        }
        let repaint = output
            .viewport_output
            .get(&egui::ViewportId::ROOT)
            .is_some_and(|v| v.repaint_delay.is_zero());
        if repaint || !self.jobs.is_empty() || self.turntable.is_some() {
            window.request_redraw();
        }
        self.after_frame(event_loop, shown)
    }

    /// The scripted screenshot, camera and pick (first frame with every file in), and the
    /// turntable's next frame.
    fn after_frame(
        &mut self,
        event_loop: &ActiveEventLoop,
        shown: Presented,
    ) -> Result<(), ViewError> {
        let (w, h) = self.size();
        if let Some(t) = self.turntable.as_mut() {
            if let (Some(gfx), Some(_)) = (self.gfx.as_ref(), self.camera.as_ref()) {
                let mut cam = t.start;
                cam.rotate(std::f32::consts::TAU * t.next as f32 / t.frames as f32, 0.0);
                let path = t.dir.join(format!("frame_{:04}.png", t.next));
                let bg = self.options.look.options.background;
                let c = cam.camera(t.size.0, t.size.1);
                let written = gfx
                    .view
                    .picture(&c, bg)
                    .map_err(ViewError::from)
                    .and_then(|rgba| write_png(&path, c.width, c.height, &rgba));
                t.next += 1;
                let done = t.next >= t.frames;
                match written {
                    Ok(()) if done => {
                        let message =
                            format!("turntable: {} frames in {}", t.frames, t.dir.display());
                        self.turntable = None;
                        self.ui.note(message);
                    }
                    Ok(()) => {}
                    Err(e) => {
                        self.turntable = None;
                        self.ui.message(e.to_string());
                    }
                }
            }
        }
        if self.scripted || shown != Presented::Shown || !self.jobs.is_empty() {
            return Ok(());
        }
        let Some(gfx) = self.gfx.as_ref() else {
            return Ok(());
        };
        self.scripted = true;
        if let Some(e) = self.failure.take() {
            return Err(e);
        }
        let Some(cam) = self.camera else {
            return Err(ViewError::Input("nothing could be opened".into()));
        };
        gfx.presenter.wait_previous()?;
        if let Some(path) = &self.options.screenshot {
            let (sw, sh) = self.options.screenshot_size.unwrap_or((w, h));
            let c = cam.camera(sw, sh);
            let rgba = gfx.view.picture(&c, self.options.look.options.background)?;
            write_png(path, sw, sh, &rgba)?;
            eprintln!("{}: {sw}×{sh} screenshot", path.display());
        }
        if let Some(path) = &self.options.save_camera {
            let (sw, sh) = self.options.screenshot_size.unwrap_or((w, h));
            write_file(path, cam.to_json(sw, sh).as_bytes())?;
        }
        if let Some((x, y)) = self.options.pick {
            let c = cam.camera(w, h);
            let picked = gfx.view.pick(&c, x, y)?;
            println!("{}", crate::ui::pick_json(&gfx.view, picked.as_ref()));
        }
        if self.options.exit {
            event_loop.exit();
        }
        Ok(())
    }

    fn act(&mut self, action: Action) {
        let (w, h) = self.size();
        match action {
            Action::Open(path) => self.open(Some(path)),
            Action::OpenDemo => self.open(None),
            Action::Screenshot { path, size } => {
                let (Some(gfx), Some(cam)) = (self.gfx.as_ref(), self.camera) else {
                    return;
                };
                let c = cam.camera(size.0, size.1);
                let result = gfx
                    .presenter
                    .wait_previous()
                    .and_then(|()| gfx.view.picture(&c, self.options.look.options.background))
                    .map_err(ViewError::from)
                    .and_then(|rgba| write_png(&path, size.0, size.1, &rgba));
                match result {
                    Ok(()) => self.ui.note(format!("{}: saved", path.display())),
                    Err(e) => self.ui.message(e.to_string()),
                }
            }
            Action::Turntable { dir, frames, size } => {
                if let Some(cam) = self.camera {
                    match std::fs::create_dir_all(&dir) {
                        Ok(()) => {
                            self.turntable = Some(Turntable {
                                dir,
                                frames: frames.max(1),
                                next: 0,
                                size,
                                start: cam,
                            })
                        }
                        Err(e) => self.ui.message(format!("{}: {e}", dir.display())),
                    }
                }
            }
            Action::SaveCamera(path) => {
                if let Some(cam) = self.camera {
                    match write_file(&path, cam.to_json(w, h).as_bytes()) {
                        Ok(()) => self.ui.note(format!("{}: camera saved", path.display())),
                        Err(e) => self.ui.message(e.to_string()),
                    }
                }
            }
            Action::LoadCamera(path) => {
                if let Some(cam) = self.camera.as_mut() {
                    let r = std::fs::read_to_string(&path)
                        .map_err(|e| e.to_string())
                        .and_then(|t| cam.load_json(&t));
                    if let Err(e) = r {
                        self.ui.message(format!("{}: {e}", path.display()));
                    }
                }
            }
            Action::Message(m) => self.ui.message(m),
            Action::Note(m) => self.ui.note(m),
        }
        self.request_redraw();
    }

    fn pick_at(&mut self, x: f32, y: f32) {
        let (w, h) = self.size();
        let (Some(gfx), Some(cam)) = (self.gfx.as_mut(), self.camera) else {
            return;
        };
        let c = cam.camera(w, h);
        let picked = gfx
            .presenter
            .wait_previous()
            .and_then(|()| gfx.view.pick(&c, x as u32, y as u32));
        match picked {
            Ok(p) => {
                println!("{}", crate::ui::pick_json(&gfx.view, p.as_ref()));
                self.ui.picked(&mut gfx.view, p)
            }
            Err(e) => self.ui.message(e.to_string()),
        }
        self.request_redraw();
    }

    fn key(&mut self, key: &Key) -> bool {
        let Some(cam) = self.camera.as_mut() else {
            return false;
        };
        match key {
            Key::Character(c) => {
                let c = c.to_ascii_uppercase();
                if let Some(v) = StandardView::ALL
                    .into_iter()
                    .find(|v| c == v.key().to_string())
                {
                    cam.standard(v);
                } else if c == "O" {
                    cam.orthographic = !cam.orthographic;
                } else {
                    return false;
                }
            }
            Key::Named(NamedKey::Home) => cam.reset(),
            _ => return false,
        }
        true
    }
}

impl ApplicationHandler for App {
    fn resumed(&mut self, event_loop: &ActiveEventLoop) {
        if self.window.is_some() {
            return;
        }
        let (w, h) = self.options.size;
        let attributes = Window::default_attributes()
            .with_title("fiblet")
            .with_inner_size(winit::dpi::PhysicalSize::new(w, h));
        let window = match event_loop.create_window(attributes) {
            Ok(w) => Arc::new(w),
            Err(e) => return self.fail(event_loop, ViewError::Window(e.to_string())),
        };
        let gfx = match open_gpu(&window, &self.options) {
            Ok(g) => g,
            Err(e) => return self.fail(event_loop, e.into()),
        };
        let max_side = gfx.view.ctx.info.max_image_dimension_2d as usize;
        self.egui_state = Some(egui_winit::State::new(
            self.egui.clone(),
            egui::ViewportId::ROOT,
            &window,
            Some(window.scale_factor() as f32),
            None,
            Some(max_side),
        ));
        self.ui.device = gfx.view.ctx.info.name.clone();
        self.gfx = Some(gfx);
        self.window = Some(window);
        let files = self.options.files.clone();
        if files.is_empty() {
            self.open(None);
        }
        for f in files {
            self.open(Some(f));
        }
        self.request_redraw();
    }

    fn window_event(&mut self, event_loop: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        let Some(window) = self.window.clone() else {
            return;
        };
        let consumed = match self.egui_state.as_mut() {
            Some(s) => {
                let r = s.on_window_event(&window, &event);
                if r.repaint {
                    window.request_redraw();
                }
                r.consumed
            }
            None => false,
        };
        match event {
            WindowEvent::CloseRequested => event_loop.exit(),
            WindowEvent::Resized(_) => {
                if let Some(g) = self.gfx.as_mut() {
                    g.presenter.resized();
                }
                window.request_redraw();
            }
            WindowEvent::RedrawRequested => {
                if let Err(e) = self.draw(event_loop) {
                    if let ViewError::Gpu(g) = &e {
                        if g.is_device_lost() {
                            // nothing on the device can be used again: say so, and stop
                            self.ui.message(format!(
                                "the GPU was lost ({g}); restart the viewer to go on"
                            ));
                        }
                    }
                    self.fail(event_loop, e);
                }
            }
            WindowEvent::ModifiersChanged(m) => self.modifiers = m.state(),
            WindowEvent::DroppedFile(path) => {
                self.open(Some(path));
                window.request_redraw();
            }
            WindowEvent::CursorMoved { position, .. } => {
                let p = (position.x as f32, position.y as f32);
                let (dx, dy) = (p.0 - self.cursor.0, p.1 - self.cursor.1);
                self.cursor = p;
                let (_, h) = self.size();
                if let (Some(d), Some(cam)) = (self.drag.as_mut(), self.camera.as_mut()) {
                    d.moved += dx.abs() + dy.abs();
                    d.last = p;
                    let moved_cut = self.modifiers.control_key()
                        && d.button == MouseButton::Left
                        && match self.gfx.as_mut() {
                            Some(g) => self
                                .ui
                                .drag_cut(&mut g.view, cam.screen_delta_mm(dx, dy, h)),
                            None => false,
                        };
                    if !moved_cut {
                        match d.button {
                            MouseButton::Left => cam.rotate(dx * 0.008, dy * 0.008),
                            _ => cam.pan(dx, dy, h),
                        }
                    }
                    window.request_redraw();
                }
            }
            WindowEvent::MouseInput { state, button, .. } => match state {
                ElementState::Pressed if !consumed => {
                    self.drag = Some(Drag {
                        button,
                        last: self.cursor,
                        moved: 0.0,
                    });
                }
                ElementState::Released => {
                    if let Some(d) = self.drag.take() {
                        if d.button == MouseButton::Left && d.moved < 3.0 {
                            self.pick_at(d.last.0, d.last.1);
                        }
                    }
                }
                _ => {}
            },
            WindowEvent::MouseWheel { delta, .. } if !consumed => {
                let lines = match delta {
                    MouseScrollDelta::LineDelta(_, y) => y,
                    MouseScrollDelta::PixelDelta(p) => p.y as f32 / 40.0,
                };
                let (w, h) = self.size();
                if let Some(cam) = self.camera.as_mut() {
                    cam.zoom_at(1.15f32.powf(lines), self.cursor.0, self.cursor.1, w, h);
                    window.request_redraw();
                }
            }
            WindowEvent::KeyboardInput { event, .. }
                if !consumed
                    && event.state == ElementState::Pressed
                    && self.key(&event.logical_key) =>
            {
                window.request_redraw();
            }
            _ => {}
        }
    }

    fn about_to_wait(&mut self, event_loop: &ActiveEventLoop) {
        if self.jobs.is_empty() && self.turntable.is_none() {
            event_loop.set_control_flow(ControlFlow::Wait);
        } else {
            // progress bars move while files load
            event_loop.set_control_flow(ControlFlow::WaitUntil(
                Instant::now() + Duration::from_millis(100),
            ));
            self.request_redraw();
        }
    }
}

/// Writes a PNG through the temporary-file-then-rename output helper.
pub fn write_png(path: &Path, width: u32, height: u32, rgba: &[u8]) -> Result<(), ViewError> {
    let png = fiblet_gpu::shade::encode_png(width, height, rgba)?;
    write_file(path, &png)
}

pub fn write_file(path: &Path, bytes: &[u8]) -> Result<(), ViewError> {
    fiblet_format::output::write_bytes(path, bytes).map_err(|e| ViewError::Output {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}
