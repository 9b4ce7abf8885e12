//! The panels: tractograms and their look, criteria, cuts, backend and culling, camera,
//! selection and output; the overlay of frame statistics; messages.

use std::path::PathBuf;
use std::sync::Arc;

use fiblet_gpu::backend::Backend;
use fiblet_gpu::colormap::ColorMap;
use fiblet_gpu::criteria::Compare;
use fiblet_gpu::interact::{Cut, CutShape, Remove};
use fiblet_gpu::pick::Pick;
use fiblet_gpu::raster::{Culling, PipelineKind};
use glam::Vec3;

use crate::camera::{OrbitCamera, StandardView};
use crate::files::{FileDialog, Purpose};
use crate::scene::{ColourSource, Layer, Shading, Totals, View};
use crate::ViewOptions;

/// What the panels ask the window to do (after the frame's interface is built).
pub enum Action {
    Open(PathBuf),
    OpenDemo,
    Screenshot {
        path: PathBuf,
        size: (u32, u32),
    },
    Turntable {
        dir: PathBuf,
        frames: u32,
        size: (u32, u32),
    },
    SaveCamera(PathBuf),
    LoadCamera(PathBuf),
    Message(String),
    Note(String),
}

/// Distinct solid colours for the second and later tractograms.
pub fn layer_colour(k: usize) -> [f32; 3] {
    const C: [[f32; 3]; 6] = [
        [0.92, 0.9, 0.85],
        [0.35, 0.75, 1.0],
        [1.0, 0.55, 0.3],
        [0.5, 0.95, 0.45],
        [0.95, 0.45, 0.85],
        [1.0, 0.9, 0.35],
    ];
    C[k % C.len()]
}

/// The last pick: layer, fiber, point under the cursor.
#[derive(Clone, Debug)]
struct Picked {
    layer: usize,
    pick: Pick,
}

pub struct UiState {
    pub device: String,
    messages: Vec<String>,
    notes: Vec<String>,
    pub progress: Vec<(String, String, Option<f32>)>,
    dialog: FileDialog,
    picked: Option<Picked>,
    screenshot_size: (u32, u32),
    turntable_frames: u32,
    /// The cut that a Ctrl-drag in the view moves.
    pub active_cut: Option<usize>,
    new_cut_axis: usize,
    show_panel: bool,
}

const AXES: [&str; 3] = [
    "x (left–right)",
    "y (posterior–anterior)",
    "z (inferior–superior)",
];

impl UiState {
    pub fn new(options: &ViewOptions) -> UiState {
        UiState {
            device: String::new(),
            messages: Vec::new(),
            notes: Vec::new(),
            progress: Vec::new(),
            dialog: FileDialog::new(),
            picked: None,
            screenshot_size: options.screenshot_size.unwrap_or((3840, 2160)),
            turntable_frames: 120,
            active_cut: None,
            new_cut_axis: 0,
            show_panel: options.panel,
        }
    }

    /// An error for the user: kept in the window until dismissed.
    pub fn message(&mut self, m: String) {
        eprintln!("fiblet view: {m}");
        self.messages.push(m);
    }

    /// A status line.
    pub fn note(&mut self, m: String) {
        self.notes.push(m);
        if self.notes.len() > 4 {
            self.notes.remove(0);
        }
    }

    /// A click in the view hit `picked` (or the background).
    pub fn picked(&mut self, view: &mut View, picked: Option<(usize, Pick)>) {
        self.picked = picked.map(|(layer, pick)| Picked { layer, pick });
        if let Some(p) = &self.picked {
            if let Some(l) = view.layers.get(p.layer) {
                self.note(format!(
                    "{}: fiber {} ({:.1} mm)",
                    l.name,
                    p.pick.fiber,
                    l.lengths.get(p.pick.fiber as usize).copied().unwrap_or(0.0)
                ));
            }
        }
    }

    /// Moves the active cut by `delta` mm (a Ctrl-drag in the view).
    pub fn drag_cut(&mut self, view: &mut View, delta: Vec3) -> bool {
        let Some(k) = self.active_cut else {
            return false;
        };
        let mut cuts = view.cuts.clone();
        let Some(c) = cuts.get_mut(k) else {
            return false;
        };
        match &mut c.shape {
            CutShape::HalfSpace { normal, offset } | CutShape::Slab { normal, offset, .. } => {
                *offset -= Vec3::from(*normal).dot(delta);
            }
            CutShape::Box { centre, .. } => {
                *centre = (Vec3::from(*centre) + delta).to_array();
            }
            CutShape::Mesh(_) => return false,
        }
        if let Err(e) = view.set_cuts(cuts) {
            self.message(e.to_string());
        }
        true
    }

    #[allow(clippy::too_many_arguments)]
    pub fn show(
        &mut self,
        root: &mut egui::Ui,
        view: &mut View,
        camera: Option<&mut OrbitCamera>,
        totals: Totals,
        vram: u64,
        actions: &mut Vec<Action>,
    ) {
        let ctx = &root.ctx().clone();
        if !self.progress.is_empty() || !self.notes.is_empty() {
            egui::Panel::bottom("status").show(root, |ui| {
                for (name, stage, fraction) in &self.progress {
                    ui.horizontal(|ui| {
                        ui.label(format!("{name}: {stage}"));
                        match fraction {
                            Some(f) => ui.add(egui::ProgressBar::new(*f).show_percentage()),
                            None => ui.spinner(),
                        };
                    });
                }
                if let Some(n) = self.notes.last() {
                    ui.label(n);
                }
            });
        }
        if self.show_panel {
            egui::Panel::left("panel")
                .resizable(true)
                .default_size(330.0)
                .show(root, |ui| {
                    egui::ScrollArea::vertical().show(ui, |ui| {
                        self.panel(ui, view, camera, actions);
                    });
                });
        }
        self.overlay(ctx, view, totals, vram);
        self.messages_window(ctx);
        if let Some(path) = self.dialog.show(ctx) {
            self.chosen(path, view, actions);
        }
    }

    fn overlay(&mut self, ctx: &egui::Context, view: &View, totals: Totals, vram: u64) {
        egui::Area::new(egui::Id::new("overlay"))
            .anchor(egui::Align2::RIGHT_TOP, [-10.0, 10.0])
            .show(ctx, |ui| {
                egui::Frame::popup(ui.style()).show(ui, |ui| {
                    ui.label(format!("{} · {}", self.device, view.backend.name()));
                    ui.label(format!("GPU {:.2} ms a frame", totals.gpu_ms));
                    ui.label(format!(
                        "fiblets decoded {} · culled {}",
                        totals.fiblets_decoded, totals.fiblets_culled
                    ));
                    ui.label(format!("segments drawn {}", totals.segments));
                    ui.label(format!("VRAM {:.1} MiB", vram as f64 / (1 << 20) as f64));
                    if ui
                        .small_button(if self.show_panel {
                            "hide panel"
                        } else {
                            "show panel"
                        })
                        .clicked()
                    {
                        self.show_panel = !self.show_panel;
                    }
                });
            });
    }

    fn messages_window(&mut self, ctx: &egui::Context) {
        if self.messages.is_empty() {
            return;
        }
        let mut dismiss = false;
        egui::Window::new("Problems")
            .anchor(egui::Align2::CENTER_TOP, [0.0, 10.0])
            .collapsible(false)
            .show(ctx, |ui| {
                for m in &self.messages {
                    ui.colored_label(egui::Color32::from_rgb(255, 120, 100), m);
                }
                dismiss = ui.button("Dismiss").clicked();
            });
        if dismiss {
            self.messages.clear();
        }
    }

    fn chosen(&mut self, path: PathBuf, view: &mut View, actions: &mut Vec<Action>) {
        match self.dialog.purpose {
            Purpose::OpenTractogram => actions.push(Action::Open(path)),
            Purpose::CutMesh => match fiblet_format::surface::read_surface(&path) {
                Ok(mesh) => {
                    let tri = fiblet_gpu::surface::TriMesh {
                        vertices: mesh.vertices,
                        triangles: mesh.triangles,
                    };
                    match fiblet_gpu::surface::SurfaceSdf::build(
                        &tri,
                        fiblet_gpu::surface::DEFAULT_SDF_NODES,
                    ) {
                        Ok(sdf) => {
                            let mut cuts = view.cuts.clone();
                            cuts.push(Cut::new(CutShape::Mesh(Arc::new(sdf)), Remove::Inside));
                            if let Err(e) = view.set_cuts(cuts) {
                                self.message(e.to_string());
                            }
                        }
                        Err(e) => self.message(format!("{}: {e}", path.display())),
                    }
                }
                Err(e) => self.message(e.to_string()),
            },
            Purpose::ExportSelection => {
                let r = self
                    .picked
                    .as_ref()
                    .and_then(|p| view.layers.get(p.layer))
                    .or(view.layers.first())
                    .map(|l| export_selection(l, &path));
                match r {
                    Some(Ok(n)) => actions.push(Action::Note(format!(
                        "{}: {n} selected fibers written",
                        path.display()
                    ))),
                    Some(Err(e)) => actions.push(Action::Message(e)),
                    None => {}
                }
            }
            Purpose::Screenshot => actions.push(Action::Screenshot {
                path,
                size: self.screenshot_size,
            }),
            Purpose::SaveCamera => actions.push(Action::SaveCamera(path)),
            Purpose::LoadCamera => actions.push(Action::LoadCamera(path)),
            Purpose::Turntable => actions.push(Action::Turntable {
                dir: path,
                frames: self.turntable_frames,
                size: self.screenshot_size,
            }),
        }
    }

    fn panel(
        &mut self,
        ui: &mut egui::Ui,
        view: &mut View,
        camera: Option<&mut OrbitCamera>,
        actions: &mut Vec<Action>,
    ) {
        ui.heading("fiblet");
        ui.horizontal(|ui| {
            if ui.button("Open…").clicked() {
                self.dialog.ask(Purpose::OpenTractogram, "");
            }
            if ui.button("Synthetic demo").clicked() {
                actions.push(Action::OpenDemo);
            }
        });
        ui.label("or drop files on the window");
        let mut remove = None;
        for k in 0..view.layers.len() {
            let changed = {
                let l = &mut view.layers[k];
                let mut changed = false;
                egui::CollapsingHeader::new(format!("{} ({} fibers)", l.name, l.fiber_count()))
                    .id_salt(("layer", k))
                    .default_open(k == 0)
                    .show(ui, |ui| {
                        ui.horizontal(|ui| {
                            ui.checkbox(&mut l.visible, "visible");
                            if ui.button("remove").clicked() {
                                remove = Some(k);
                            }
                        });
                        ui.label(format!(
                            "{} segments, {} kept · {:.1} MiB of fiblets ({:.2} B/segment)",
                            l.segment_count(),
                            l.kept,
                            l.fiblet_bytes as f64 / (1 << 20) as f64,
                            l.fiblet_bytes as f64 / l.segment_count().max(1) as f64
                        ));
                        changed |= look_panel(ui, l, k);
                        changed |= criteria_panel(ui, l, k);
                    });
                changed
            };
            if changed {
                if let Err(e) = view.layers[k].refresh_states() {
                    self.message(e.to_string());
                }
            }
        }
        if let Some(k) = remove {
            view.layers.remove(k);
            self.picked = None;
        }
        ui.separator();
        self.cuts_panel(ui, view);
        ui.separator();
        backend_panel(ui, view);
        ui.separator();
        if let Some(cam) = camera {
            ui.label("Camera (drag: turn · right/middle drag: pan · wheel: zoom at the cursor)");
            ui.horizontal_wrapped(|ui| {
                for v in StandardView::ALL {
                    if ui.button(format!("{} {}", v.key(), v.name())).clicked() {
                        cam.standard(v);
                    }
                }
                if ui.button("Home reset").clicked() {
                    cam.reset();
                }
            });
            ui.checkbox(&mut cam.orthographic, "orthographic (O)");
            ui.horizontal(|ui| {
                if ui.button("Save camera…").clicked() {
                    self.dialog.ask(Purpose::SaveCamera, "camera.json");
                }
                if ui.button("Load camera…").clicked() {
                    self.dialog.ask(Purpose::LoadCamera, "");
                }
            });
        }
        ui.separator();
        self.selection_panel(ui, view);
        ui.separator();
        ui.label("Output (rendered offscreen at this size)");
        ui.horizontal(|ui| {
            ui.add(egui::DragValue::new(&mut self.screenshot_size.0).range(16..=16384));
            ui.label("×");
            ui.add(egui::DragValue::new(&mut self.screenshot_size.1).range(16..=16384));
        });
        ui.horizontal(|ui| {
            if ui.button("Screenshot…").clicked() {
                self.dialog.ask(Purpose::Screenshot, "fiblet.png");
            }
            ui.add(egui::DragValue::new(&mut self.turntable_frames).range(2..=3600));
            if ui.button("Turntable frames…").clicked() {
                self.dialog.ask(Purpose::Turntable, "turntable");
            }
        });
    }

    fn cuts_panel(&mut self, ui: &mut egui::Ui, view: &mut View) {
        ui.label("Cuts (Ctrl-drag in the view moves the active one)");
        let (lo, hi) = view.bounds().unwrap_or(([-1.0; 3], [1.0; 3]));
        let mut cuts = view.cuts.clone();
        let mut changed = false;
        let mut remove = None;
        for (k, c) in cuts.iter_mut().enumerate() {
            ui.horizontal(|ui| {
                if ui
                    .radio(self.active_cut == Some(k), "")
                    .on_hover_text("active: Ctrl-drag moves it")
                    .clicked()
                {
                    self.active_cut = Some(k);
                }
                match &mut c.shape {
                    CutShape::HalfSpace { normal, offset } => {
                        let a = axis_of(*normal);
                        let side = if normal[a] > 0.0 { ">" } else { "<" };
                        ui.label(format!("plane {} {side}", ["x", "y", "z"][a]));
                        let mut at = -*offset * normal[a];
                        if ui
                            .add(egui::Slider::new(&mut at, lo[a]..=hi[a]).suffix(" mm"))
                            .changed()
                        {
                            *offset = -at * normal[a];
                            changed = true;
                        }
                        if ui.small_button("flip").clicked() {
                            *normal = normal.map(|v| -v);
                            *offset = -*offset;
                            changed = true;
                        }
                    }
                    CutShape::Slab {
                        normal,
                        offset,
                        half_width,
                    } => {
                        let a = axis_of(*normal);
                        ui.label(format!("slab {}", ["x", "y", "z"][a]));
                        let mut at = -*offset;
                        changed |= ui
                            .add(egui::Slider::new(&mut at, lo[a]..=hi[a]).suffix(" mm"))
                            .changed();
                        *offset = -at;
                        changed |= ui
                            .add(
                                egui::DragValue::new(half_width)
                                    .range(0.1..=500.0)
                                    .prefix("±"),
                            )
                            .changed();
                    }
                    CutShape::Box { centre, half, .. } => {
                        ui.label("box");
                        for c in centre.iter_mut() {
                            changed |= ui.add(egui::DragValue::new(c).speed(0.5)).changed();
                        }
                        for s in half.iter_mut() {
                            changed |= ui
                                .add(
                                    egui::DragValue::new(s)
                                        .speed(0.5)
                                        .range(0.5..=1000.0)
                                        .prefix("½"),
                                )
                                .changed();
                        }
                    }
                    CutShape::Mesh(_) => {
                        ui.label("mesh");
                    }
                }
                let mut outside = c.remove == Remove::Outside;
                if ui.checkbox(&mut outside, "keep inside").changed() {
                    c.remove = if outside {
                        Remove::Outside
                    } else {
                        Remove::Inside
                    };
                    changed = true;
                }
                if ui.small_button("✖").clicked() {
                    remove = Some(k);
                }
            });
        }
        if let Some(k) = remove {
            cuts.remove(k);
            self.active_cut = None;
            changed = true;
        }
        ui.horizontal(|ui| {
            egui::ComboBox::from_id_salt("cut axis")
                .selected_text(AXES[self.new_cut_axis])
                .show_ui(ui, |ui| {
                    for (i, a) in AXES.iter().enumerate() {
                        ui.selectable_value(&mut self.new_cut_axis, i, *a);
                    }
                });
        });
        ui.horizontal(|ui| {
            let a = self.new_cut_axis;
            let mid = (lo[a] + hi[a]) * 0.5;
            let mut n = [0.0; 3];
            n[a] = 1.0;
            let add = |cuts: &mut Vec<Cut>, c: Cut| {
                cuts.push(c);
                cuts.len() - 1
            };
            if ui.button("+ plane").clicked() {
                self.active_cut = Some(add(
                    &mut cuts,
                    Cut::new(
                        CutShape::HalfSpace {
                            normal: n,
                            offset: -mid,
                        },
                        Remove::Outside,
                    ),
                ));
                changed = true;
            }
            if ui.button("+ slab").clicked() {
                self.active_cut = Some(add(
                    &mut cuts,
                    Cut::new(
                        CutShape::Slab {
                            normal: n,
                            offset: -mid,
                            half_width: ((hi[a] - lo[a]) * 0.05).max(1.0),
                        },
                        Remove::Outside,
                    ),
                ));
                changed = true;
            }
            if ui.button("+ box").clicked() {
                let c = Vec3::from(lo).lerp(Vec3::from(hi), 0.5);
                let h = (Vec3::from(hi) - Vec3::from(lo)) * 0.15;
                self.active_cut = Some(add(
                    &mut cuts,
                    Cut::new(
                        CutShape::aabb((c - h).into(), (c + h).into()),
                        Remove::Inside,
                    ),
                ));
                changed = true;
            }
            if ui.button("+ mesh…").clicked() {
                self.dialog.ask(Purpose::CutMesh, "");
            }
        });
        if changed {
            if let Err(e) = view.set_cuts(cuts) {
                self.message(e.to_string());
            }
        }
    }

    fn selection_panel(&mut self, ui: &mut egui::Ui, view: &mut View) {
        ui.label("Selection (click a fiber)");
        let Some(p) = self.picked.clone() else {
            ui.label("nothing picked");
            return;
        };
        let Some(l) = view.layers.get_mut(p.layer) else {
            return;
        };
        let f = p.pick.fiber as usize;
        ui.label(format!(
            "{}: fiber {f}, {:.1} mm, point {} at ({:.1}, {:.1}, {:.1}) mm",
            l.name,
            l.lengths.get(f).copied().unwrap_or(0.0),
            p.pick.nearest_point,
            p.pick.nearest_mm[0],
            p.pick.nearest_mm[1],
            p.pick.nearest_mm[2]
        ));
        for d in l.host.streamline_data.iter().filter(|d| d.columns == 1) {
            if let Some(v) = d.data.get(f) {
                ui.label(format!("{} = {v}", d.name));
            }
        }
        let mut changed = false;
        ui.horizontal_wrapped(|ui| {
            if ui.button("select").clicked() {
                l.selected[f] = !l.selected[f];
                l.look.options.highlight = true;
                changed = true;
            }
            if ui.button("isolate").clicked() {
                let keep: Vec<bool> = (0..l.fiber_count())
                    .map(|i| l.selected[i] || i == f)
                    .collect();
                l.hidden_by_hand = keep.iter().map(|k| !k).collect();
                changed = true;
            }
            if ui.button("hide").clicked() {
                l.hidden_by_hand[f] = true;
                for i in 0..l.fiber_count() {
                    if l.selected[i] {
                        l.hidden_by_hand[i] = true;
                    }
                }
                changed = true;
            }
            if ui.button("invert").clicked() {
                l.selected.iter_mut().for_each(|s| *s = !*s);
                changed = true;
            }
            if ui.button("show all").clicked() {
                l.hidden_by_hand.iter_mut().for_each(|h| *h = false);
                changed = true;
            }
            if ui.button("clear").clicked() {
                l.selected.iter_mut().for_each(|s| *s = false);
                changed = true;
            }
        });
        let n = l.selected.iter().filter(|s| **s).count();
        ui.horizontal(|ui| {
            ui.label(format!("{n} selected"));
            if ui.button("Export selection…").clicked() {
                self.dialog.ask(Purpose::ExportSelection, "selection.tck");
            }
        });
        if changed {
            if let Err(e) = l.refresh_states() {
                self.message(e.to_string());
            }
        }
    }
}

fn axis_of(n: [f32; 3]) -> usize {
    (0..3)
        .max_by(|&a, &b| n[a].abs().total_cmp(&n[b].abs()))
        .unwrap_or(0)
}

/// The look of one tractogram; true when the fiber colours must be recomputed.
fn look_panel(ui: &mut egui::Ui, l: &mut Layer, k: usize) -> bool {
    let before = l.look.clone();
    egui::ComboBox::from_id_salt(("shading", k))
        .selected_text(l.look.shading.name())
        .show_ui(ui, |ui| {
            for s in Shading::ALL {
                ui.selectable_value(&mut l.look.shading, s, s.name());
            }
        });
    if l.look.shading == Shading::Colormap {
        ui.horizontal(|ui| {
            egui::ComboBox::from_id_salt(("colormap", k))
                .selected_text(format!("{:?}", l.look.colormap).to_lowercase())
                .show_ui(ui, |ui| {
                    for m in [
                        ColorMap::Viridis,
                        ColorMap::Magma,
                        ColorMap::Grey,
                        ColorMap::Coolwarm,
                    ] {
                        ui.selectable_value(
                            &mut l.look.colormap,
                            m,
                            format!("{m:?}").to_lowercase(),
                        );
                    }
                });
            let label = match &l.look.colour_by {
                ColourSource::Length => "length".to_string(),
                ColourSource::Distance => "distance".to_string(),
                ColourSource::Property(p) => p.clone(),
            };
            let props = l.properties();
            egui::ComboBox::from_id_salt(("colour by", k))
                .selected_text(label)
                .show_ui(ui, |ui| {
                    ui.selectable_value(&mut l.look.colour_by, ColourSource::Length, "length");
                    ui.selectable_value(&mut l.look.colour_by, ColourSource::Distance, "distance");
                    for p in props {
                        ui.selectable_value(
                            &mut l.look.colour_by,
                            ColourSource::Property(p.clone()),
                            p,
                        );
                    }
                });
            ui.checkbox(&mut l.look.reversed, "reversed");
        });
    }
    let o = &mut l.look.options;
    ui.horizontal_wrapped(|ui| {
        ui.checkbox(&mut o.lighting, "lighting");
        ui.checkbox(&mut o.ssao, "SSAO");
        ui.checkbox(&mut o.fxaa, "FXAA");
        ui.checkbox(&mut o.depth_cue, "depth cue");
        ui.checkbox(&mut o.highlight, "highlight selection");
    });
    ui.horizontal(|ui| {
        ui.label("solid");
        ui.color_edit_button_rgb(&mut o.solid);
        ui.label("background");
        ui.color_edit_button_rgb(&mut o.background);
    });
    // only these change the per-fiber colour words
    before.shading != l.look.shading
        || before.colormap != l.look.colormap
        || before.colour_by != l.look.colour_by
        || before.reversed != l.look.reversed
}

/// The criteria sliders; true when they changed.
fn criteria_panel(ui: &mut egui::Ui, l: &mut Layer, k: usize) -> bool {
    let before = l.filters.clone();
    let longest = l.lengths.iter().copied().fold(0.0f32, f32::max).max(1.0);
    ui.label("Criteria");
    let mut min = l.filters.min_length.unwrap_or(0.0);
    let mut max = l.filters.max_length.unwrap_or(longest);
    ui.add(egui::Slider::new(&mut min, 0.0..=longest).text("min length mm"));
    ui.add(egui::Slider::new(&mut max, 0.0..=longest).text("max length mm"));
    l.filters.min_length = (min > 0.0).then_some(min);
    l.filters.max_length = (max < longest).then_some(max);
    let (lo, hi) = l.bounds();
    let mut near_on = l.filters.near.is_some();
    let (mut c, mut r) = l.filters.near.unwrap_or((
        [0, 1, 2].map(|a| (lo[a] + hi[a]) * 0.5),
        ((hi[0] - lo[0]) * 0.1).max(1.0),
    ));
    ui.horizontal(|ui| {
        ui.checkbox(&mut near_on, "near");
        for a in 0..3 {
            ui.add(
                egui::DragValue::new(&mut c[a])
                    .speed(0.5)
                    .range(lo[a]..=hi[a]),
            );
        }
        ui.add(
            egui::DragValue::new(&mut r)
                .speed(0.2)
                .range(0.1..=500.0)
                .prefix("r "),
        );
    });
    l.filters.near = near_on.then_some((c, r));
    let props = l.properties();
    if !props.is_empty() {
        let mut on = l.filters.property.is_some();
        let (mut name, mut cmp, mut v) =
            l.filters
                .property
                .clone()
                .unwrap_or((props[0].clone(), Compare::GreaterEqual, 0.0));
        ui.horizontal(|ui| {
            ui.checkbox(&mut on, "where");
            egui::ComboBox::from_id_salt(("property", k))
                .selected_text(name.clone())
                .show_ui(ui, |ui| {
                    for p in &props {
                        ui.selectable_value(&mut name, p.clone(), p);
                    }
                });
            let ge = cmp == Compare::GreaterEqual;
            if ui.selectable_label(ge, "≥").clicked() {
                cmp = Compare::GreaterEqual;
            }
            if ui.selectable_label(!ge, "≤").clicked() {
                cmp = Compare::LessEqual;
            }
            ui.add(egui::DragValue::new(&mut v).speed(0.01));
        });
        l.filters.property = on.then_some((name, cmp, v));
    }
    before != l.filters
}

fn backend_panel(ui: &mut egui::Ui, view: &mut View) {
    let info = view.ctx.info.clone();
    ui.horizontal(|ui| {
        ui.label("backend");
        egui::ComboBox::from_id_salt("backend")
            .selected_text(view.backend.name())
            .show_ui(ui, |ui| {
                for b in Backend::ALL {
                    if b.draws_fiblets() && b.available_on(&info) {
                        ui.selectable_value(&mut view.backend, b, b.name());
                    }
                }
            });
        ui.label("culling");
        egui::ComboBox::from_id_salt("culling")
            .selected_text(view.culling.name())
            .show_ui(ui, |ui| {
                for c in Culling::ALL {
                    ui.selectable_value(&mut view.culling, c, c.name());
                }
            });
    });
    if view.backend == Backend::Raster(PipelineKind::Lines) {
        view.backend = Backend::fastest_for(&info);
    }
}

/// Writes the selected fibers of `l` (any format; `.fiblet` compressed); returns how many.
fn export_selection(l: &Layer, path: &std::path::Path) -> Result<usize, String> {
    let n = l.selected.iter().filter(|s| **s).count();
    if n == 0 {
        return Err("nothing is selected: click a fiber, then select".into());
    }
    let t = fiblet_format::open::subset(&l.host, &l.selected);
    if fiblet_format::open::is_fiblet(path) {
        let params = fiblet_codec::EncodeParams {
            irregular: fiblet_codec::Irregular::Encode,
            ..Default::default()
        };
        let enc = fiblet_codec::encode(&t.points, &t.offsets, &params)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        fiblet_format::fiblet_file::write_fiblet(
            path,
            &enc,
            Default::default(),
            &t.point_data,
            &t.streamline_data,
        )
        .map_err(|e| e.to_string())?;
    } else {
        fiblet_format::write(path, &t, &Default::default()).map_err(|e| e.to_string())?;
    }
    Ok(n)
}

/// The pick of a scripted run, as `fiblet pick --json` prints it, with the tractogram's name.
pub fn pick_json(view: &View, picked: Option<&(usize, Pick)>) -> String {
    match picked {
        None => serde_json::json!({ "fiber": null }).to_string(),
        Some((k, p)) => {
            let l = &view.layers[*k];
            let f = p.fiber as usize;
            let mut props = serde_json::Map::new();
            for d in l.host.streamline_data.iter().filter(|d| d.columns == 1) {
                if let Some(v) = d.data.get(f) {
                    props.insert(d.name.clone(), serde_json::json!(v));
                }
            }
            serde_json::json!({
                "tractogram": l.name,
                "fiber": p.fiber,
                "length_mm": l.lengths.get(f),
                "surface_mm": p.surface_mm,
                "nearest_point": p.nearest_point,
                "nearest_mm": p.nearest_mm,
                "properties": props,
            })
            .to_string()
        }
    }
}
