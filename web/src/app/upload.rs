//! The upload controls: the mode and the config (TOML over the defaults)
//! of the sessions uploads create, the upload button and its progress.
//! The page does the upload itself (a picked or a dropped file), so the
//! options are handed to it whenever they change, not only on a pick.

use egui::Color32;

use super::{App, rect4};

/// What the next upload's session runs with.
pub(super) struct UploadOptions {
    pub(super) mode: String,
    /// TOML over the defaults; empty or only comments for the defaults.
    pub(super) config: String,
    show_config: bool,
    /// The options last handed to the page.
    sent: Option<(String, String)>,
}

impl Default for UploadOptions {
    fn default() -> Self {
        Self {
            mode: "baseline".into(),
            config: String::new(),
            show_config: false,
            sent: None,
        }
    }
}

impl UploadOptions {
    /// The options differ from what the page has.
    fn changed(&self) -> bool {
        self.sent
            .as_ref()
            .is_none_or(|(m, c)| *m != self.mode || *c != self.config)
    }

    /// The mode and config, for a rerun in them.
    pub(super) fn options(&self) -> (&str, &str) {
        (&self.mode, &self.config)
    }

    /// For the test hook: what the next upload's session gets.
    pub(super) fn json(&self) -> serde_json::Value {
        serde_json::json!({ "mode": self.mode, "config": self.config })
    }

    /// A config that sets something (not blank, not only comments).
    fn has_config(&self) -> bool {
        self.config.lines().any(|l| {
            let l = l.trim();
            !l.is_empty() && !l.starts_with('#')
        })
    }
}

const CONFIG_HINT: &str = "# TOML over the defaults (assets/config/default.toml\n\
                           # lists every key), e.g.\n\
                           # [input]\n\
                           # scan_topic = \"/scan_front\"";

impl App {
    /// The top bar's mode, Config and Upload.
    pub(super) fn upload_controls(&mut self, ui: &mut egui::Ui) {
        let o = &mut self.upload;
        egui::ComboBox::from_id_salt("mode")
            .selected_text(o.mode.clone())
            .show_ui(ui, |ui| {
                for m in ["baseline", "improved"] {
                    ui.selectable_value(&mut o.mode, m.to_string(), m);
                }
            });
        let label = if o.has_config() {
            "Config ●"
        } else {
            "Config"
        };
        let config = ui
            .toggle_value(&mut o.show_config, label)
            .on_hover_text("The config of the sessions uploads create");
        self.rects.config_button = rect4(config.rect);
        let upload = ui.button("Upload log…");
        self.rects.upload = rect4(upload.rect);
        if upload.clicked() {
            self.backend.pick_and_upload();
        }
    }

    /// The last upload's progress, or why it failed.
    pub(super) fn upload_status(&mut self, ui: &mut egui::Ui) {
        if let Some(u) = self.backend.upload() {
            match &u.error {
                Some(e) => {
                    // One line, cut to the bar, all of it on hover: a TOML
                    // error spans several, its reason on the last.
                    let reason = e.lines().rfind(|l| !l.trim().is_empty());
                    let text = format!("{}: {}", u.name, reason.unwrap_or_default());
                    let label = egui::RichText::new(text).color(Color32::RED);
                    ui.add(egui::Label::new(label).truncate()).on_hover_text(e);
                }
                None => {
                    let f = if u.total > 0.0 {
                        (u.sent / u.total) as f32
                    } else {
                        0.0
                    };
                    ui.add(egui::ProgressBar::new(f).desired_width(160.0).text(format!(
                        "{} {:.0}%",
                        u.name,
                        100.0 * f
                    )));
                }
            }
        }
    }

    /// The config editor, while it is open.
    pub(super) fn config_window(&mut self, ctx: &egui::Context) {
        self.rects.config_text = None;
        let mut open = self.upload.show_config;
        if !open {
            return;
        }
        egui::Window::new("Session config")
            .open(&mut open)
            .default_width(420.0)
            .show(ctx, |ui| {
                ui.label(
                    "Uploads from now on create their sessions with this config; \
                     the server refuses one it cannot use, naming the key.",
                );
                let text = ui.add(
                    egui::TextEdit::multiline(&mut self.upload.config)
                        .code_editor()
                        .desired_rows(8)
                        .desired_width(f32::INFINITY)
                        .hint_text(CONFIG_HINT),
                );
                self.rects.config_text = Some(rect4(text.rect));
                if ui.button("Defaults").clicked() {
                    self.upload.config.clear();
                }
            });
        self.upload.show_config = open;
    }

    /// Hands the page the options if they changed this frame (after the
    /// top bar and the config window).
    pub(super) fn hand_options_to_page(&mut self) {
        let o = &mut self.upload;
        if o.changed() {
            self.backend.set_upload_options(&o.mode, &o.config);
            o.sent = Some((o.mode.clone(), o.config.clone()));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::UploadOptions;

    #[test]
    fn only_a_config_that_sets_something_counts() {
        let mut o = UploadOptions::default();
        assert!(!o.has_config());
        o.config = "  \n# a comment\n   # another\n".into();
        assert!(!o.has_config());
        o.config.push_str("[input]\n");
        assert!(o.has_config());
    }
}
