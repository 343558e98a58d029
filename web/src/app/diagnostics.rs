//! The diagnostics window: the filter's innovations, NIS and adapted
//! noise, points per scan through each filter, the headings by the walls,
//! scan-matching scores and the real-time factor, for the selected run and
//! the run overlaid on it.

use egui::Color32;
use egui_plot::{HLine, Legend, Line, LineStyle, Plot, PlotPoints, PlotUi, VLine};

use super::App;
use crate::model::LiveMap;

/// One measurement's (odometry or pose) filter updates of a run, as plot
/// points of `value`.
fn filter_series(
    l: &LiveMap,
    odometry: bool,
    value: impl Fn(&crate::model::FilterPoint) -> f64,
) -> Vec<[f64; 2]> {
    l.filter
        .iter()
        .filter(|f| f.odometry == odometry)
        .map(|f| [f.t, value(f)])
        .collect()
}

/// How a diagnostics plot's y axis maps its values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum YAxis {
    Linear,
    /// Values plotted as log₁₀ and labelled in powers of ten: noise
    /// variances of one run span several decades (a matched pose's 4·10⁻⁶
    /// m² beside a speed's 10⁻² (m/s)²), which a linear axis draws as lines
    /// on zero.
    Decades,
}

impl YAxis {
    /// `[t, value]` points as this axis plots them: on [`YAxis::Decades`]
    /// their log₁₀, values ≤ 0 (no logarithm) left out.
    fn plotted(self, points: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
        match self {
            YAxis::Linear => points,
            YAxis::Decades => points
                .into_iter()
                .filter(|p| p[1] > 0.0)
                .map(|[t, v]| [t, v.log10()])
                .collect(),
        }
    }

    /// `plot`'s grid, axis labels and hover text for values plotted by
    /// [`YAxis::plotted`].
    fn configure(self, plot: Plot<'_>) -> Plot<'_> {
        match self {
            YAxis::Linear => plot,
            YAxis::Decades => plot
                // A line per decade, or per 2, 5, … decades where they would
                // crowd; egui paints no label closer than ~20 points to the
                // next, and the grid's base step stands for ~8.
                .y_grid_spacer(|input| {
                    let (lo, hi) = input.bounds;
                    if !(lo.is_finite() && hi.is_finite()) {
                        return Vec::new();
                    }
                    // At most ~50 lines however far the view is zoomed out.
                    let step = [1.0, 2.0, 5.0, 10.0, 20.0, 50.0]
                        .into_iter()
                        .find(|s| *s >= 3.0 * input.base_step_size)
                        .unwrap_or(100.0)
                        .max(((hi - lo) / 50.0).ceil());
                    ((lo / step).ceil() as i64..=(hi / step).floor() as i64)
                        .map(|k| egui_plot::GridMark {
                            value: k as f64 * step,
                            step_size: step,
                        })
                        .collect()
                })
                .y_axis_formatter(|mark, _| format!("1e{}", mark.value.round()))
                .label_formatter(|hover| {
                    let (name, at) = match hover {
                        egui_plot::HoverPosition::NearDataPoint {
                            plot_name,
                            position,
                            ..
                        } => (*plot_name, position),
                        egui_plot::HoverPosition::Elsewhere { position } => ("", position),
                    };
                    Some(format!(
                        "{name}\nt = {:.1} s\n{:.3e}",
                        at.x,
                        10f64.powf(at.y)
                    ))
                }),
        }
    }
}

/// A diagnostics plot under its title, with a legend and, when the timeline
/// is scrubbed back, a line at its time (`cursor`, on the plots' axis).
fn titled_plot(
    ui: &mut egui::Ui,
    title: &str,
    id: &str,
    height: f32,
    cursor: Option<f64>,
    body: impl FnOnce(&mut PlotUi<'_>),
) {
    titled_plot_on(ui, title, id, height, YAxis::Linear, cursor, body);
}

/// [`titled_plot`] on a chosen y axis.
fn titled_plot_on(
    ui: &mut egui::Ui,
    title: &str,
    id: &str,
    height: f32,
    y_axis: YAxis,
    cursor: Option<f64>,
    body: impl FnOnce(&mut PlotUi<'_>),
) {
    ui.label(title);
    y_axis
        .configure(Plot::new(id).height(height))
        // Small and see-through: these plots are short, and an opaque
        // legend hid a third of each.
        .legend(
            Legend::default()
                .text_style(egui::TextStyle::Small)
                .background_alpha(0.4),
        )
        .show(ui, |p| {
            body(p);
            if let Some(t) = cursor {
                // A colour of its own, so the series keep theirs; no name,
                // so no legend entry.
                p.vline(VLine::new("", t).color(Color32::from_gray(150)));
            }
        });
}

impl App {
    /// With the diagnostics open, asks once for the wall windows of each
    /// plotted run that has finished.
    pub(super) fn fetch_wall_windows(&mut self) {
        if !self.show_diagnostics {
            return;
        }
        let plotted = [
            self.selected.clone(),
            self.overlay.as_ref().map(|o| o.id.clone()),
        ];
        for id in plotted.into_iter().flatten() {
            let finished = self
                .sessions
                .iter()
                .any(|s| s.id == id && s.state == "finished");
            if finished && !self.wall_windows.contains_key(&id) {
                self.backend.fetch_session(&id);
                self.wall_windows.insert(id, None);
            }
        }
    }

    pub(super) fn diagnostics(&mut self, ui: &mut egui::Ui) {
        self.overlay_choice(ui);
        let mode_of = |id: &str| {
            self.sessions
                .iter()
                .find(|s| s.id == id)
                .map_or_else(|| id.to_string(), |s| s.mode.clone())
        };
        let mut runs: Vec<(String, &LiveMap)> = Vec::new();
        // Each run's session, in the same order.
        let mut run_ids: Vec<&str> = Vec::new();
        if let Some(id) = &self.selected {
            runs.push((mode_of(id), &self.live));
            run_ids.push(id);
        }
        if let Some(o) = &self.overlay {
            let mut label = mode_of(&o.id);
            if runs.iter().any(|(l, _)| *l == label) {
                label = format!("{label}, overlay");
            }
            runs.push((label, &o.live));
            run_ids.push(&o.id);
        }
        // Where the timeline stands, when it is scrubbed back: a line on
        // every plot.
        let cursor = self.timeline_cursor_s();
        let filtered: Vec<&(String, &LiveMap)> =
            runs.iter().filter(|(_, l)| !l.filter.is_empty()).collect();
        if filtered.is_empty() {
            ui.label("No filter updates: the extrapolator (baseline mode) has none.");
        } else {
            // A log without an IMU drives the filter by its odometry and
            // updates it with matched poses only; one with an IMU updates
            // it with both.
            let sensors = [(true, "odometry"), (false, "pose")];
            let present = |odometry: bool| {
                filtered
                    .iter()
                    .any(|(_, l)| l.filter.iter().any(|f| f.odometry == odometry))
            };
            // Slips are told from the wheels' odometry updates.
            let nis_title = if present(true) {
                "AUKF normalised innovation squared per measurement, its χ² bound, \
                 and the wheel slips it flagged (dashed)"
            } else {
                "AUKF normalised innovation squared per measurement, and its χ² bound"
            };
            titled_plot(ui, nis_title, "nis", 110.0, cursor, |p| {
                // One colour per run, so all of a run's slips share its
                // legend entry's.
                let colours = [
                    Color32::from_rgb(230, 110, 30),
                    Color32::from_rgb(160, 90, 210),
                ];
                for ((label, l), colour) in filtered.iter().zip(colours) {
                    for (k, &t) in l.slips.iter().enumerate() {
                        p.vline(
                            VLine::new(format!("slip ({label})"), t)
                                .color(colour)
                                .style(LineStyle::dashed_dense())
                                .id(("slip", label.as_str(), k)),
                        );
                    }
                }
                for (odometry, sensor) in sensors.into_iter().filter(|(o, _)| present(*o)) {
                    for (label, l) in &filtered {
                        let nis = filter_series(l, odometry, |f| f.nis);
                        p.line(Line::new(
                            format!("NIS {sensor} ({label})"),
                            PlotPoints::from(nis),
                        ));
                    }
                    let bound = filtered.iter().find_map(|(_, l)| {
                        l.filter
                            .iter()
                            .find(|f| f.odometry == odometry)
                            .and_then(|f| f.bound)
                    });
                    if let Some(b) = bound {
                        p.hline(HLine::new(format!("χ² bound ({sensor})"), b));
                    }
                }
            });
            titled_plot(
                ui,
                "AUKF innovation: odometry speed (m/s) and yaw rate (rad/s), matched pose x and y (m)",
                "innovation",
                90.0,
                cursor,
                |p| {
                    let terms = [
                        (true, 0, "speed"),
                        (true, 1, "yaw rate"),
                        (false, 0, "pose x"),
                        (false, 1, "pose y"),
                    ];
                    for (label, l) in &filtered {
                        for (odometry, i, term) in terms {
                            let nu = filter_series(l, odometry, |f| f.innovation[i]);
                            if !nu.is_empty() {
                                p.line(Line::new(
                                    format!("{term} ({label})"),
                                    PlotPoints::from(nu),
                                ));
                            }
                        }
                    }
                },
            );
            let noise_axis = YAxis::Decades;
            titled_plot_on(
                ui,
                "Adapted noise, log scale: R (first term, per measurement) and Q (v)",
                "noise",
                90.0,
                noise_axis,
                cursor,
                |p| {
                    for (label, l) in &filtered {
                        for (odometry, sensor) in sensors {
                            let r = noise_axis.plotted(filter_series(l, odometry, |f| f.r0));
                            if !r.is_empty() {
                                p.line(Line::new(
                                    format!("R {sensor} ({label})"),
                                    PlotPoints::from(r),
                                ));
                            }
                        }
                        let q = noise_axis.plotted(l.filter.iter().map(|f| [f.t, f.q_v]).collect());
                        p.line(Line::new(format!("Q v ({label})"), PlotPoints::from(q)));
                    }
                },
            );
        }
        let series = |l: &LiveMap, f: fn(&crate::model::ScanPoint) -> f64| -> Vec<[f64; 2]> {
            l.scans.iter().map(|s| [s.t, f(s)]).collect()
        };
        titled_plot(
            ui,
            "Points per scan through each filter",
            "points",
            110.0,
            cursor,
            |p| {
                for (i, (label, l)) in runs.iter().enumerate() {
                    // The range and voxel filters are the same in both
                    // modes: the selected run's (the first) are enough.
                    if i == 0 {
                        p.line(Line::new(
                            "range filter",
                            PlotPoints::from(series(l, |s| f64::from(s.points_in))),
                        ));
                        p.line(Line::new(
                            "voxel",
                            PlotPoints::from(series(l, |s| f64::from(s.points_voxel))),
                        ));
                    }
                    p.line(Line::new(
                        format!("matched ({label})"),
                        PlotPoints::from(series(l, |s| f64::from(s.points))),
                    ));
                }
            },
        );
        // A finished run's headings by the walls, from its session (the
        // live feed does not carry them).
        let walls: Vec<(&String, Vec<[f64; 2]>)> = runs
            .iter()
            .zip(&run_ids)
            .filter_map(|((label, l), id)| {
                let windows = self.wall_windows.get(*id)?.as_ref()?;
                let series = l.wall_series(windows);
                (!series.is_empty()).then_some((label, series))
            })
            .collect();
        if !walls.is_empty() {
            titled_plot(
                ui,
                "Heading by the walls, once run: each 20 s window's mean wall offset from \
                 the map's main direction (°), at the window's start; a map that turns moves it",
                "walls",
                90.0,
                cursor,
                |p| {
                    for (label, series) in walls {
                        p.line(Line::new(
                            format!("wall offset ({label})"),
                            PlotPoints::from(series),
                        ));
                    }
                },
            );
        }
        titled_plot(ui, "Scan-matching score", "score", 90.0, cursor, |p| {
            for (label, l) in &runs {
                p.line(Line::new(
                    format!("score ({label})"),
                    PlotPoints::from(series(l, |s| s.score)),
                ));
            }
        });
        titled_plot(
            ui,
            "Real-time factor: log time over wall time, per 5 s of log",
            "realtime",
            90.0,
            cursor,
            |p| {
                for (label, l) in &runs {
                    p.line(Line::new(
                        format!("× real time ({label})"),
                        PlotPoints::from(l.realtime_series(5.0)),
                    ));
                }
            },
        );
        for (label, l) in &runs {
            if let Some(p) = &l.progress {
                let latency = p
                    .scan_latency_s
                    .map(|s| format!(", scans stamped {s:.2} s late"))
                    .unwrap_or_default();
                ui.label(format!(
                    "{label}: {} scans, {:.0} s of log, {:.1}× real time{latency}",
                    p.scans, p.log_time_s, p.realtime_factor
                ));
            }
        }
    }

    /// The overlay picker: the same log's other run by default, any other
    /// session that has run, or none.
    fn overlay_choice(&mut self, ui: &mut egui::Ui) {
        let current = self.overlay.as_ref().map(|o| o.id.clone());
        let name_of = |id: &str| {
            self.sessions
                .iter()
                .find(|s| s.id == id)
                .map_or_else(|| id.to_string(), |s| format!("{} ({})", s.name, s.mode))
        };
        let mut choice = current.clone();
        ui.horizontal(|ui| {
            ui.label("Overlay");
            egui::ComboBox::from_id_salt("overlay")
                .selected_text(current.as_deref().map_or("none".into(), name_of))
                .show_ui(ui, |ui| {
                    ui.selectable_value(&mut choice, None, "none");
                    for s in &self.sessions {
                        let ran =
                            matches!(s.state.as_str(), "finished" | "running" | "interrupted");
                        if ran && Some(&s.id) != self.selected.as_ref() {
                            let label = format!("{} ({})", s.name, s.mode);
                            ui.selectable_value(&mut choice, Some(s.id.clone()), label);
                        }
                    }
                });
        });
        if choice != current {
            self.overlay_auto = false;
            self.set_overlay(choice);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::YAxis;

    #[test]
    fn a_decades_axis_plots_log10_and_drops_what_has_no_logarithm() {
        let plotted =
            YAxis::Decades.plotted(vec![[0.0, 4e-6], [1.0, 0.0], [2.0, -1.0], [3.0, 100.0]]);
        assert_eq!(plotted.len(), 2);
        assert_eq!(plotted[0][0], 0.0);
        assert!((plotted[0][1] - 4e-6f64.log10()).abs() < 1e-12);
        assert_eq!(plotted[1], [3.0, 2.0]);
    }
}
