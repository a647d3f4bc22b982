//! Live plots of kinetic energy and density error over simulated time, and,
//! for the validation scenes, the simulation over the published data.

use super::app::FlotApp;
use super::validation::{Overlay, centrelines};
use eframe::egui;
use egui_plot::{Corner, GridInput, GridMark, Legend, Line, MarkerShape, Plot, Points};
use flot::params::format_number;

impl FlotApp {
    pub(super) fn plots(&mut self, ui: &mut egui::Ui) {
        let h = &self.state.history;
        let ke: Vec<[f64; 2]> = h.iter().map(|s| [s.time, s.kinetic_energy]).collect();
        let err: Vec<[f64; 2]> = h
            .iter()
            .map(|s| [s.time, 100.0 * s.max_density_error])
            .collect();
        let count = match self.state.overlay {
            None => 2.0,
            Some(Overlay::DamBreak { .. }) => 3.0,
            Some(Overlay::Cavity { .. }) => 4.0,
        };
        let gaps = (count - 1.0) * ui.spacing().item_spacing.x;
        let width = (ui.available_width() - gaps) / count;
        let height = ui.available_height().max(60.0);
        let plot = |id: &str, x: &str, y: &str| {
            Plot::new(id.to_owned())
                .width(width)
                .height(height)
                .x_axis_label(x.to_owned())
                .y_axis_label(y.to_owned())
                .y_axis_min_width(40.0)
                .allow_scroll(false)
        };
        // Published data as hollow markers in the text colour (black on light,
        // white on dark), as in the validation report.
        let marker = ui.visuals().strong_text_color();
        let reference = |name: &str, points: Vec<[f64; 2]>| {
            Points::new(name.to_owned(), points)
                .shape(MarkerShape::Circle)
                .radius(3.5)
                .filled(false)
                .color(marker)
        };
        // A violent start (the seed's random scene: 2e9 J/m at t = 0, 1e3 a
        // second later) flattens a linear axis; on the log axis the plot holds
        // log10 of the values and its ticks and hover read them back.
        let log = self.settings.log_plots;
        let history_plot =
            |ui: &mut egui::Ui, id: &str, y: &str, name: &str, points: Vec<[f64; 2]>| {
                let plot = plot(id, "t [s]", y);
                if log {
                    plot.y_grid_spacer(decade_marks)
                        .y_axis_formatter(|mark, _| log_tick(mark.value))
                        .label_formatter(|hover| {
                            let (egui_plot::HoverPosition::NearDataPoint { position, .. }
                            | egui_plot::HoverPosition::Elsewhere { position }) = hover;
                            Some(format!(
                                "t = {} s\n{}",
                                format_number(position.x, 4),
                                format_number(10f64.powf(position.y), 3)
                            ))
                        })
                        .show(ui, |p| {
                            p.line(Line::new(name.to_owned(), log_points(&points)))
                        });
                } else {
                    plot.include_y(0.0)
                        .show(ui, |p| p.line(Line::new(name.to_owned(), points)));
                }
            };
        ui.horizontal(|ui| {
            history_plot(
                ui,
                "kinetic_energy",
                "kinetic energy [J/m]",
                "kinetic energy",
                ke,
            );
            history_plot(ui, "density_error", "max ρ/ρ₀ − 1 [%]", "max ρ/ρ₀ − 1", err);
            match &self.state.overlay {
                None => {}
                Some(Overlay::DamBreak {
                    reference: table, ..
                }) => {
                    let front = self.state.front.clone();
                    plot("surge_front", "T = t·√(2g/a)", "front Z = x/a")
                        .legend(Legend::default().position(Corner::LeftTop))
                        .include_x(0.0)
                        .include_x(3.4)
                        .include_y(1.0)
                        .include_y(4.2)
                        .show(ui, |p| {
                            p.points(reference("Martin & Moyce 1952", table.points.clone()));
                            p.line(Line::new("flot", front));
                        });
                }
                Some(Overlay::Cavity {
                    lid,
                    side,
                    re,
                    u,
                    v,
                }) => {
                    let Some(grid) = self.state.sim.grid() else {
                        return;
                    };
                    let (su, sv) = centrelines(&grid, *lid, *side);
                    let label = format!("flot, Re = {re:.0}");
                    plot("centreline_u", "u/U on x = L/2", "y/L")
                        .legend(Legend::default().position(Corner::RightBottom))
                        .show(ui, |p| {
                            p.points(reference("Ghia 1982, Re = 100", u.clone()));
                            p.line(Line::new(label.clone(), su));
                        });
                    plot("centreline_v", "x/L", "v/U on y = L/2")
                        .legend(Legend::default().position(Corner::LeftBottom))
                        .show(ui, |p| {
                            p.points(reference("Ghia 1982, Re = 100", v.points.clone()));
                            p.line(Line::new(label, sv));
                        });
                }
            }
        });
    }
}

/// (t, y) as (t, log10 y) for a log axis; values ≤ 0 (and non-finite ones)
/// have no logarithm and are left out.
pub(super) fn log_points(points: &[[f64; 2]]) -> Vec<[f64; 2]> {
    points
        .iter()
        .filter(|[_, y]| *y > 0.0 && y.is_finite())
        .map(|&[t, y]| [t, y.log10()])
        .collect()
}

/// The label of a log axis's mark at log10 value `log_value`: plain from 0.01
/// to 1000, one digit and a power of ten beyond (1e5, 2e-4), so that a column
/// of decades reads alike.
pub(super) fn log_tick(log_value: f64) -> String {
    let v = 10f64.powf(log_value);
    if (1e-2..1e4).contains(&v) {
        format_number(v, 2)
    } else {
        format!("{v:.0e}")
    }
}

/// Grid marks of a log10 axis: each decade, and 2× and 5× within it while
/// fewer than four decades show (the plain spacer would mark log10 values
/// such as 0.5, that is 3.16). A decade's step size is the largest of 1, 2,
/// 5, 10, … that divides its exponent: egui_plot labels a mark only where
/// its step spans 20 points, so over many decades 10⁰, 10⁵, 10¹⁰ keep their
/// labels while the others stay bare lines.
pub(super) fn decade_marks(input: GridInput) -> Vec<GridMark> {
    let (lo, hi) = input.bounds;
    if !(lo.is_finite() && hi.is_finite()) || hi - lo > 600.0 {
        return Vec::new();
    }
    let fine = hi - lo < 4.0;
    let mut marks = Vec::new();
    for k in (lo.floor() as i32)..=(hi.ceil() as i32) {
        let step_size = [100, 50, 20, 10, 5, 2]
            .into_iter()
            .find(|d| k % d == 0)
            .map_or(1.0, f64::from);
        let k = f64::from(k);
        marks.push(GridMark {
            value: k,
            step_size,
        });
        if fine {
            for m in [2f64, 5.0] {
                marks.push(GridMark {
                    value: k + m.log10(),
                    step_size: 0.1,
                });
            }
        }
    }
    marks.retain(|m| (lo..=hi).contains(&m.value));
    marks
}
