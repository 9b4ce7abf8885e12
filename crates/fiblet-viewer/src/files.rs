//! A file dialog inside the window (egui): a folder's entries, tractogram and mesh files
//! first, so that opening works the same on any desktop and under Xvfb.

use std::path::{Path, PathBuf};

/// Extensions the dialog lists.
const TRACTOGRAMS: [&str; 7] = ["tck", "trk", "vtk", "trx", "fft", "fiblet", "zst"];

pub struct FileDialog {
    pub open: bool,
    dir: PathBuf,
    typed: String,
    /// What the chosen path is for.
    pub purpose: Purpose,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Purpose {
    OpenTractogram,
    CutMesh,
    ExportSelection,
    Screenshot,
    SaveCamera,
    LoadCamera,
    Turntable,
}

impl Purpose {
    fn title(self) -> &'static str {
        match self {
            Purpose::OpenTractogram => "Open a tractogram",
            Purpose::CutMesh => "Cut by a closed mesh (.obj, .ply, .stl)",
            Purpose::ExportSelection => "Export the selection (.tck, .trk, .vtk, .trx, .fiblet)",
            Purpose::Screenshot => "Save a screenshot (.png)",
            Purpose::SaveCamera => "Save the camera (.json)",
            Purpose::LoadCamera => "Load a camera (.json)",
            Purpose::Turntable => "Turntable frames into the folder",
        }
    }

    /// Whether the path is typed as a new name rather than picked from the list.
    fn saves(self) -> bool {
        matches!(
            self,
            Purpose::ExportSelection
                | Purpose::Screenshot
                | Purpose::SaveCamera
                | Purpose::Turntable
        )
    }

    fn lists(self, path: &Path) -> bool {
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        match self {
            Purpose::OpenTractogram => TRACTOGRAMS.contains(&ext.as_str()),
            Purpose::CutMesh => matches!(ext.as_str(), "obj" | "ply" | "stl"),
            Purpose::LoadCamera | Purpose::SaveCamera => ext == "json",
            _ => true,
        }
    }
}

impl FileDialog {
    pub fn new() -> FileDialog {
        let dir = std::env::current_dir().unwrap_or_else(|_| PathBuf::from("/"));
        FileDialog {
            open: false,
            dir,
            typed: String::new(),
            purpose: Purpose::OpenTractogram,
        }
    }

    pub fn ask(&mut self, purpose: Purpose, default_name: &str) {
        self.open = true;
        self.purpose = purpose;
        self.typed = default_name.to_string();
    }

    /// Shows the dialog; returns the chosen path once.
    pub fn show(&mut self, ctx: &egui::Context) -> Option<PathBuf> {
        if !self.open {
            return None;
        }
        let mut chosen = None;
        let mut open = true;
        egui::Window::new(self.purpose.title())
            .open(&mut open)
            .default_width(460.0)
            .show(ctx, |ui| {
                ui.horizontal(|ui| {
                    if ui.button("⬆").on_hover_text("parent folder").clicked() {
                        if let Some(p) = self.dir.parent() {
                            self.dir = p.to_path_buf();
                        }
                    }
                    ui.label(self.dir.display().to_string());
                });
                let mut entries: Vec<(bool, PathBuf)> = std::fs::read_dir(&self.dir)
                    .map(|rd| {
                        rd.filter_map(|e| e.ok())
                            .map(|e| (e.path().is_dir(), e.path()))
                            .filter(|(d, p)| *d || self.purpose.lists(p))
                            .filter(|(_, p)| {
                                !p.file_name()
                                    .is_some_and(|n| n.to_string_lossy().starts_with('.'))
                            })
                            .collect()
                    })
                    .unwrap_or_default();
                entries.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
                egui::ScrollArea::vertical()
                    .max_height(320.0)
                    .show(ui, |ui| {
                        for (is_dir, path) in entries {
                            let name = path
                                .file_name()
                                .map(|n| n.to_string_lossy().into_owned())
                                .unwrap_or_default();
                            let label = if is_dir {
                                format!("📁 {name}")
                            } else {
                                name.clone()
                            };
                            if ui.selectable_label(false, label).clicked() {
                                if is_dir {
                                    self.dir = path;
                                } else if self.purpose.saves() {
                                    self.typed = name;
                                } else {
                                    chosen = Some(path);
                                }
                            }
                        }
                    });
                ui.separator();
                ui.horizontal(|ui| {
                    ui.label("name");
                    ui.text_edit_singleline(&mut self.typed);
                    let verb = if self.purpose.saves() { "Save" } else { "Open" };
                    if ui.button(verb).clicked() && !self.typed.trim().is_empty() {
                        let typed = PathBuf::from(self.typed.trim());
                        chosen = Some(if typed.is_absolute() {
                            typed
                        } else {
                            self.dir.join(typed)
                        });
                    }
                });
            });
        if chosen.is_some() || !open {
            self.open = false;
        }
        chosen
    }
}
