//! What the bridge tells its operator about its own state (waiting, ready, lost, back): one
//! line per note, which `nfft run` prints from the report's `notes`, and the same news by
//! STATUSTEXT while the vehicle's link is up, so the ground station hears it too (ArduPilot
//! forwards a companion's STATUSTEXT).

use std::time::Instant;

use mavlink::dialects::ardupilotmega::MavSeverity;

use crate::link::messages::statustext;
use crate::link::{LinkHandle, LinkState};

/// One thing the bridge said, in order.
#[derive(Clone, Debug, PartialEq)]
pub struct Note {
    /// Wall time since the bridge started, s.
    pub wall_s: f64,
    pub text: String,
}

/// Where notes go: the log, the list a report carries, and the vehicle.
pub struct Announcer {
    link: LinkHandle,
    started: Instant,
    notes: Vec<Note>,
    sink: Option<NoteSink>,
}

/// Told the whole list after each note.
pub type NoteSink = Box<dyn Fn(&[Note]) + Send + Sync>;

impl Announcer {
    pub fn new(link: LinkHandle, started: Instant) -> Self {
        Self {
            link,
            started,
            notes: Vec::new(),
            sink: None,
        }
    }

    /// Hands the list of notes to `sink` after each one (the bridge's report carries it).
    pub fn publishing(mut self, sink: NoteSink) -> Self {
        self.sink = Some(sink);
        self
    }

    /// Says `text` on the console; `gcs` (at most 50 characters reach the vehicle) goes by
    /// STATUSTEXT when the link is up. A link that is down cannot carry it, and a note about
    /// the past is no use later, so it is not queued.
    pub fn say(&mut self, text: impl Into<String>, gcs: Option<(MavSeverity, &str)>) {
        let text = text.into();
        tracing::info!("{text}");
        if let Some((severity, short)) = gcs {
            if self.link.status().borrow().state == LinkState::Connected {
                let _ = self.link.try_send(statustext(severity, short));
            }
        }
        self.notes.push(Note {
            wall_s: self.started.elapsed().as_secs_f64(),
            text,
        });
        if let Some(sink) = &self.sink {
            sink(&self.notes);
        }
    }

    pub fn notes(&self) -> &[Note] {
        &self.notes
    }

    pub fn elapsed_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }
}
