//! egui's texture changes of one frame, cleared however the frame ends: egui asserts (in
//! debug builds) that a dropped `TexturesDelta` was handled, and an error part-way through a
//! frame must not turn into that panic.

pub struct Textures(pub egui::TexturesDelta);

impl Drop for Textures {
    fn drop(&mut self) {
        self.0.clear();
    }
}
