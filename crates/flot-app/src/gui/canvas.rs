//! The central canvas: the rasterised particles or grid cells as one
//! texture, streamlines, the mouse tools, the colour legend and the
//! instability overlay.

use super::app::FlotApp;
use super::state::{Interaction, ToolKind};
use crate::render::{ColorRange, RenderStyle, ViewTransform, grid, rasterize};
use eframe::egui::{self, Color32, Pos2, Rect, Sense, Stroke, Vec2 as EVec2};
use flot::Vec2;
use flot::params::format_number;
use flot::scene::SolverConfig;
use flot::sph::SphMethod;
use web_time::Instant;

/// Margin around the domain inside the canvas (points).
const MARGIN: f32 = 12.0;
/// Streamlines drawn over a grid scene when they are on.
const STREAMLINES: usize = 24;

fn from_egui(p: Pos2) -> Vec2 {
    Vec2::new(p.x, p.y)
}

/// The canvas's world ↔ screen mapping (in points) for a domain of `size`.
pub fn canvas_view(rect: Rect, size: Vec2) -> ViewTransform {
    ViewTransform::fit(
        size,
        from_egui(rect.min),
        rect.width(),
        rect.height(),
        MARGIN,
    )
}

impl FlotApp {
    /// Draws the canvas into all the space left and handles the mouse.
    pub(super) fn canvas(&mut self, ui: &mut egui::Ui) {
        let (rect, response) = ui.allocate_exact_size(ui.available_size(), Sense::click_and_drag());
        let domain = self.state.scene.domain.max();
        let view = canvas_view(rect, domain);
        self.canvas_rect = Some(rect);
        // Rasterise in pixels, relative to the canvas's top-left corner, when
        // anything shown changed; at most the largest texture the GPU takes on
        // either side (a 4K or HiDPI canvas can exceed 2048 px, egui's default),
        // stretched over the canvas then.
        let max_side = ui.ctx().input(|i| i.max_texture_side).max(1);
        let ppp = ui.ctx().pixels_per_point();
        let ppp = ppp.min(max_side as f32 / rect.width().max(rect.height()).max(1.0));
        let (w, h) = (
            ((rect.width() * ppp).round() as usize).clamp(1, max_side),
            ((rect.height() * ppp).round() as usize).clamp(1, max_side),
        );
        // FLIP scenes have both: particles, or cells on request.
        let particles = self.state.sim.particles().is_some();
        let style = RenderStyle {
            field: self.settings.color,
            grid_field: if particles {
                self.settings.flip_cell_color
            } else {
                self.settings.grid_color
            },
            range: self.settings.range,
            radius_factor: self.settings.radius_factor,
            cells: particles && self.settings.flip_cells,
        };
        let key = (
            [w, h],
            style,
            self.settings.streamlines,
            self.state.generation,
        );
        if self.drawn != Some(key) || self.texture.is_none() || self.force_raster {
            let start = Instant::now();
            self.image.reset(w, h, crate::render::BACKGROUND);
            let local = ViewTransform::fit(domain, Vec2::ZERO, rect.width(), rect.height(), MARGIN)
                .scaled(ppp);
            let legend = rasterize(&mut self.image, &local, &self.state.sim, &style);
            // Traced with the picture, not every frame: the flow changes
            // only when the picture does.
            self.streamlines = match self.state.sim.grid() {
                Some(g) if self.settings.streamlines => grid::streamlines(&g, STREAMLINES),
                _ => Vec::new(),
            };
            let pixels = self
                .image
                .pixels
                .iter()
                .map(|&[r, g, b, a]| Color32::from_rgba_premultiplied(r, g, b, a))
                .collect();
            let color_image = egui::ColorImage::new([w, h], pixels);
            match self.texture.as_mut() {
                Some(t) => t.set(color_image, egui::TextureOptions::NEAREST),
                None => {
                    self.texture = Some(ui.ctx().load_texture(
                        "particles",
                        color_image,
                        egui::TextureOptions::NEAREST,
                    ));
                }
            }
            self.raster_seconds = start.elapsed().as_secs_f64();
            self.legend = legend;
            self.drawn = Some(key);
        } else {
            self.raster_seconds = 0.0;
        }

        let painter = ui.painter_at(rect);
        if let Some(t) = &self.texture {
            painter.image(
                t.id(),
                rect,
                Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)),
                Color32::WHITE,
            );
        }

        let line = Stroke::new(1.0, Color32::from_white_alpha(170));
        for l in &self.streamlines {
            let points = l
                .iter()
                .map(|&p| {
                    let s = view.to_screen(p);
                    Pos2::new(s.x, s.y)
                })
                .collect();
            painter.add(egui::Shape::line(points, line));
        }
        self.mouse(ui, &response, &view, &painter);
        self.draw_legend(&painter, rect);
        self.overlays(ui, rect);
    }

    fn mouse(
        &mut self,
        ui: &egui::Ui,
        response: &egui::Response,
        view: &ViewTransform,
        painter: &egui::Painter,
    ) {
        let size = self.state.scene.domain.max();
        let radius = self.settings.tool_radius * size.max_element();
        let (modifiers, primary, secondary, delta, dt) = ui.input(|i| {
            (
                i.modifiers,
                i.pointer.primary_down(),
                i.pointer.secondary_down(),
                i.pointer.delta(),
                i.unstable_dt.max(1e-3),
            )
        });
        let pos = response
            .hover_pos()
            .or(if response.is_pointer_button_down_on() {
                response.interact_pointer_pos()
            } else {
                None
            });
        let mut tool = None;
        if let Some(pos) = pos {
            let world = view.to_world(from_egui(pos));
            let active = response.is_pointer_button_down_on() && (primary || secondary);
            let grid = self.state.sim.grid().is_some();
            let kind = if grid && modifiers.alt {
                if secondary {
                    ToolKind::Unpaint
                } else {
                    ToolKind::Paint
                }
            } else if modifiers.shift {
                ToolKind::Pour
            } else if modifiers.ctrl || modifiers.command {
                ToolKind::Erase
            } else if secondary {
                ToolKind::Repel
            } else if self.state.grabbed.is_some() || self.state.obstacle_at(world).is_some() {
                ToolKind::Drag
            } else {
                ToolKind::Attract
            };
            let color = match kind {
                ToolKind::Attract => Color32::from_rgb(120, 200, 255),
                ToolKind::Repel => Color32::from_rgb(255, 150, 90),
                ToolKind::Pour => Color32::from_rgb(140, 230, 140),
                ToolKind::Erase => Color32::from_rgb(230, 110, 110),
                ToolKind::Drag => Color32::from_rgb(250, 230, 120),
                ToolKind::Paint | ToolKind::Unpaint => Color32::from_rgb(200, 200, 210),
            };
            let stroke = Stroke::new(if active { 2.0 } else { 1.0 }, color.gamma_multiply(0.9));
            painter.circle_stroke(pos, radius * view.scale, stroke);
            if active {
                let velocity = Vec2::new(delta.x, -delta.y) / (view.scale * dt);
                tool = Some(Interaction {
                    kind,
                    position: world,
                    radius,
                    strength: self.settings.tool_strength,
                    velocity: velocity.clamp_length_max(5.0),
                });
            }
        }
        self.state.interact(tool);
    }

    fn draw_legend(&self, painter: &egui::Painter, rect: Rect) {
        let Some(legend) = self.legend else {
            return;
        };
        let map = legend.scalar.color_map();
        let bar = Rect::from_min_size(
            // Below the two-line title.
            Pos2::new(rect.right() - 36.0, rect.top() + 58.0),
            EVec2::new(14.0, (rect.height() * 0.4).clamp(60.0, 240.0)),
        );
        let font = egui::FontId::proportional(13.0);
        let text = Color32::from_gray(225);
        let mode = match self.settings.range {
            ColorRange::Auto => "auto range",
            ColorRange::Fixed { .. } => "fixed range",
        };
        let title = painter.layout_no_wrap(
            format!("{}\n{mode}", legend.scalar.title()),
            font.clone(),
            text,
        );
        let max = painter.layout_no_wrap(format_number(legend.max as f64, 3), font.clone(), text);
        let min = painter.layout_no_wrap(format_number(legend.min as f64, 3), font, text);

        // A dark backing keeps the legend readable over the fluid.
        let label_x = bar.left() - 6.0;
        let left = (bar.right() - title.size().x).min(label_x - max.size().x.max(min.size().x));
        let backing = Rect::from_min_max(
            Pos2::new(left - 6.0, rect.top() + 4.0),
            Pos2::new(bar.right() + 6.0, bar.bottom() + 12.0),
        );
        painter.rect_filled(backing, 4.0, Color32::from_black_alpha(160));

        let n = 48;
        for k in 0..n {
            let t = 1.0 - (k as f32 + 0.5) / n as f32;
            let [r, g, b] = map.map(t);
            let y0 = bar.top() + bar.height() * k as f32 / n as f32;
            let y1 = bar.top() + bar.height() * (k + 1) as f32 / n as f32;
            painter.rect_filled(
                Rect::from_min_max(Pos2::new(bar.left(), y0), Pos2::new(bar.right(), y1 + 0.5)),
                0.0,
                Color32::from_rgb(r, g, b),
            );
        }
        painter.rect_stroke(
            bar,
            0.0,
            Stroke::new(1.0, Color32::GRAY),
            egui::StrokeKind::Outside,
        );
        let title_pos = Pos2::new(bar.right() - title.size().x, rect.top() + 8.0);
        let max_pos = Pos2::new(label_x - max.size().x, bar.top() - 0.5 * max.size().y);
        let min_pos = Pos2::new(label_x - min.size().x, bar.bottom() - 0.5 * min.size().y);
        painter.galley(title_pos, title, text);
        painter.galley(max_pos, max, text);
        painter.galley(min_pos, min, text);
    }

    fn overlays(&mut self, ui: &mut egui::Ui, rect: Rect) {
        if let Some(msg) = self.state.failure.clone() {
            let area = Rect::from_center_size(
                rect.center(),
                EVec2::new((rect.width() - 40.0).clamp(100.0, 520.0), 130.0),
            );
            ui.scope_builder(egui::UiBuilder::new().max_rect(area), |ui| {
                egui::Frame::popup(ui.style()).show(ui, |ui| {
                    // "Stopped", not "unstable": a step refused before it ran
                    // (too many viscous sub-steps) lands here too.
                    ui.colored_label(
                        Color32::from_rgb(255, 120, 100),
                        "Simulation stopped: paused",
                    );
                    ui.label(msg);
                    // Not "raise the sound speed": DFSPH, FLIP and the grid have none.
                    ui.label(
                        "Change what the message names, or lower the time step (CFL, max dt); then reset.",
                    );
                    if ui.button("Reset (R)").clicked() {
                        self.state.reset();
                    }
                });
            });
        } else if self.state.slower_than_asked() {
            ui.painter().text(
                Pos2::new(rect.left() + 8.0, rect.top() + 8.0),
                egui::Align2::LEFT_TOP,
                format!(
                    "slower than asked: {} of time scale ×{}{}",
                    percent(self.state.speed_ratio),
                    self.state.scene.run.time_scale,
                    slow_hint(&self.state.scene.solver)
                ),
                egui::FontId::proportional(14.0),
                Color32::from_rgb(255, 200, 90),
            );
        }
    }
}

/// What makes a slow scene faster, for the "slower than asked" line: WCSPH's
/// step is bound by its sound speed (9.3e-5 s over the default scene's first
/// 0.2 s), DFSPH's by the flow (1.9e-3 s; 15× fewer steps over the 10k peer
/// run's 0.5 s).
pub(super) fn slow_hint(solver: &SolverConfig) -> &'static str {
    match solver {
        SolverConfig::Sph(p) if p.method == SphMethod::Wcsph => {
            " · pressure solver DFSPH takes 10–20× longer steps"
        }
        _ => "",
    }
}

/// A ratio as a percentage with about two significant digits.
pub fn percent(ratio: f64) -> String {
    let p = 100.0 * ratio;
    if p >= 10.0 {
        format!("{p:.0}%")
    } else if p >= 1.0 {
        format!("{p:.1}%")
    } else {
        format!("{p:.2}%")
    }
}
