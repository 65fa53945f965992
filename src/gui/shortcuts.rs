//! Every action and its key, in one table: the key dispatch and Help ▸ Shortcuts both read it.

use egui::{Key, KeyboardShortcut, Modifiers};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    PlayPause,
    ShuttleBack,
    Pause,
    ShuttleForward,
    StepBack,
    StepForward,
    Home,
    End,
    Merge,
    Split,
    /// Assign the selected tracklet to the person on row n (1-based) of the people panel.
    AssignToRow(usize),
    NewPerson,
    Spurious,
    SpuriousDetection,
    Rename,
    Lock,
    Undo,
    Redo,
    ToggleSkeletons,
    ToggleBoxes,
    ToggleLabels,
    ToggleTrails,
    ToggleReprojection,
    Maximise,
    Deselect,
    Open,
    RunPipeline,
    Recluster,
    Cancel,
    FrameTime,
    Help,
    /// Review queue: the decision shown is right / wrong (Space skips it there).
    QueueAccept,
    QueueReject,
}

pub struct Shortcut {
    pub keys: KeyboardShortcut,
    pub action: Action,
    pub what: &'static str,
}

const fn k(m: Modifiers, key: Key, action: Action, what: &'static str) -> Shortcut {
    Shortcut { keys: KeyboardShortcut::new(m, key), action, what }
}

const NONE: Modifiers = Modifiers::NONE;
const CMD: Modifiers = Modifiers::COMMAND;
const SHIFT: Modifiers = Modifiers::SHIFT;
const CMD_SHIFT: Modifiers = Modifiers::COMMAND.plus(Modifiers::SHIFT);

/// More specific combinations come first: Ctrl+Shift+Z must be tried before Ctrl+Z.
pub const SHORTCUTS: &[Shortcut] = &[
    k(CMD_SHIFT, Key::Z, Action::Redo, "Redo"),
    k(CMD, Key::Y, Action::Redo, "Redo"),
    k(CMD, Key::Z, Action::Undo, "Undo (each edit is one step)"),
    k(CMD, Key::O, Action::Open, "Open a scene folder"),
    k(CMD, Key::R, Action::RunPipeline, "Run the pipeline (stale and missing stages)"),
    k(CMD_SHIFT, Key::R, Action::Recluster, "Re-cluster with my edits"),
    k(CMD, Key::Period, Action::Cancel, "Cancel the running work"),
    k(NONE, Key::Space, Action::PlayPause, "Play / pause (in the review queue: skip the decision)"),
    k(NONE, Key::Enter, Action::QueueAccept, "Review queue: accept the decision shown"),
    k(NONE, Key::X, Action::QueueReject, "Review queue: reject it (split / keep apart)"),
    k(NONE, Key::J, Action::ShuttleBack, "Play backwards (again: faster)"),
    k(NONE, Key::K, Action::Pause, "Pause"),
    k(NONE, Key::L, Action::ShuttleForward, "Play forwards (again: faster)"),
    k(NONE, Key::ArrowLeft, Action::StepBack, "One frame back"),
    k(NONE, Key::ArrowRight, Action::StepForward, "One frame forward"),
    k(NONE, Key::Home, Action::Home, "First frame"),
    k(NONE, Key::End, Action::End, "Last frame"),
    k(NONE, Key::M, Action::Merge, "Merge the selected people (into the first selected)"),
    k(NONE, Key::S, Action::Split, "Split the selected person: the selected tracklets, or else at the playhead"),
    k(NONE, Key::Num1, Action::AssignToRow(1), "Assign the selected tracklet to the person on row 1"),
    k(NONE, Key::Num2, Action::AssignToRow(2), "… row 2"),
    k(NONE, Key::Num3, Action::AssignToRow(3), "… row 3"),
    k(NONE, Key::Num4, Action::AssignToRow(4), "… row 4"),
    k(NONE, Key::Num5, Action::AssignToRow(5), "… row 5"),
    k(NONE, Key::Num6, Action::AssignToRow(6), "… row 6"),
    k(NONE, Key::Num7, Action::AssignToRow(7), "… row 7"),
    k(NONE, Key::Num8, Action::AssignToRow(8), "… row 8"),
    k(NONE, Key::Num9, Action::AssignToRow(9), "… row 9"),
    k(NONE, Key::N, Action::NewPerson, "Make the selected tracklet a new person"),
    k(SHIFT, Key::Delete, Action::SpuriousDetection, "Mark the selected detection spurious"),
    k(NONE, Key::Delete, Action::Spurious, "Mark the selected tracklet spurious"),
    k(NONE, Key::F2, Action::Rename, "Rename the selected person"),
    k(CMD, Key::L, Action::Lock, "Lock / unlock the selected person"),
    k(NONE, Key::B, Action::ToggleBoxes, "Show / hide boxes"),
    k(NONE, Key::E, Action::ToggleSkeletons, "Show / hide skeletons"),
    k(NONE, Key::T, Action::ToggleLabels, "Show / hide labels"),
    k(NONE, Key::R, Action::ToggleTrails, "Show / hide tracklet trails"),
    k(NONE, Key::P, Action::ToggleReprojection, "Show / hide the 3D skeletons reprojected into the views"),
    k(NONE, Key::F, Action::Maximise, "Maximise the hovered camera (double-click does too) / back to the grid"),
    k(NONE, Key::Escape, Action::Deselect, "Clear the selection"),
    k(NONE, Key::F12, Action::FrameTime, "Frame-time overlay"),
    k(NONE, Key::F1, Action::Help, "This list"),
];

/// The actions whose keys were pressed this frame (each key fires at most one action).
pub fn pressed(ctx: &egui::Context) -> Vec<Action> {
    // while typing (a rename) keys belong to the text field, except Escape
    let typing = ctx.egui_wants_keyboard_input();
    let mut out = Vec::new();
    ctx.input_mut(|i| {
        for s in SHORTCUTS {
            if typing && s.action != Action::Deselect {
                continue;
            }
            if i.consume_shortcut(&s.keys) {
                out.push(s.action);
            }
        }
    });
    out
}

/// Help ▸ Shortcuts.
pub fn help_window(ctx: &egui::Context, open: &mut bool) {
    egui::Window::new("Shortcuts").open(open).resizable(false).show(ctx, |ui| {
        egui::Grid::new("shortcuts").striped(true).show(ui, |ui| {
            for s in SHORTCUTS {
                ui.monospace(ctx.format_shortcut(&s.keys));
                ui.label(s.what);
                ui.end_row();
            }
            ui.monospace("double-click");
            ui.label("Maximise a camera / back to the grid");
            ui.end_row();
            ui.monospace("click / Ctrl+click");
            ui.label("Select a detection (its tracklet and person) / add to the selection");
            ui.end_row();
            ui.monospace("drag");
            ui.label("A detection onto a person in the people panel: assign its tracklet");
            ui.end_row();
        });
    });
}
