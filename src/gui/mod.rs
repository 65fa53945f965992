//! The review GUI (eframe + egui on wgpu): synced camera views with every detection in its
//! person's colour, the people panel, edits with undo, the pipeline running in the background.
//! It owns no algorithm: the review model (`crate::review`), the pipeline runner and the proxies do
//! the work; these files draw them and route input to them.

mod app;
mod crops;
mod cut_panel;
mod edit;
mod feeds;
mod palette;
mod people;
mod pipeline_panel;
mod queue_panel;
mod session;
mod shortcuts;
mod timeline;
mod tsne_panel;
mod viewport3d;
mod views;
mod work;

pub use app::{act_on, AppOptions, ReviewApp};
pub use cut_panel::{camera_at, shot_at_playhead, start_render, CutView};
pub use palette::person_colour;
pub use queue_panel::QueueView;
pub use session::{load, Session, Tab};
pub use shortcuts::{Action, SHORTCUTS};
pub use tsne_panel::{inside_polygon, DescriptorSet, TsneView};
pub use viewport3d::View3d;
pub use views::grid_shape;

impl eframe::App for ReviewApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.show(ui);
    }
}

/// Opens the window (on `scene` if given) and returns when it is closed. `TROUPE_RENDERER=glow`
/// picks the OpenGL renderer instead of wgpu.
pub fn run(scene: Option<std::path::PathBuf>, tab: Tab) -> anyhow::Result<()> {
    let renderer = match std::env::var("TROUPE_RENDERER").as_deref() {
        Ok("glow") => eframe::Renderer::Glow,
        _ => eframe::Renderer::Wgpu,
    };
    let options = eframe::NativeOptions {
        renderer,
        viewport: egui::ViewportBuilder::default().with_title("Troupe").with_inner_size([1600.0, 1000.0]),
        ..Default::default()
    };
    eframe::run_native(
        "Troupe",
        options,
        Box::new(move |cc| {
            let mut app =
                ReviewApp::new(&cc.egui_ctx, None, AppOptions::default()).with_wgpu(cc.wgpu_render_state.as_ref());
            app.start_tab = tab;
            if let Some(s) = scene {
                app.open(&cc.egui_ctx, s);
            }
            Ok(Box::new(app))
        }),
    )
    .map_err(|e| anyhow::anyhow!("cannot open the window: {e}"))
}
