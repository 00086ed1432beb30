//! The view's inputs in one table: what the keyboard handler dispatches on and what the panel's
//! shortcut list shows are both read from [`SHORTCUTS`], so a key cannot be bound without being
//! listed, or listed without being bound.

use super::controls::Motion;
use egui::Key;

/// What pressing a key once does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyAction {
    /// Switch between orbit and fly navigation.
    ToggleNavigation,
    ResetCamera,
    /// Preset view `n` of the six axis views (+x −x +y −y +z −z).
    Preset(usize),
    Screenshot,
    /// The panel's "save mesh".
    SaveMesh,
}

/// An axis of the fly motion ([`Motion`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlyAxis {
    Right,
    Up,
    Forward,
}

/// The input of one row of the shortcut list.
#[derive(Debug, Clone, Copy)]
pub enum Input {
    /// A mouse gesture on the image (the camera handles it).
    Mouse(&'static str),
    /// Keys pressed once, each with its action (several: listed as a range).
    Press(&'static [(Key, KeyAction)]),
    /// Two keys held to move along an axis: the one towards −, then the one towards +.
    Hold {
        minus: Key,
        plus: Key,
        axis: FlyAxis,
    },
    /// Shift held: the fly motion four times faster.
    Fast,
}

/// One row of the shortcut list.
#[derive(Debug, Clone, Copy)]
pub struct Shortcut {
    pub input: Input,
    pub what: &'static str,
}

const PRESETS: &[(Key, KeyAction)] = &[
    (Key::Num1, KeyAction::Preset(0)),
    (Key::Num2, KeyAction::Preset(1)),
    (Key::Num3, KeyAction::Preset(2)),
    (Key::Num4, KeyAction::Preset(3)),
    (Key::Num5, KeyAction::Preset(4)),
    (Key::Num6, KeyAction::Preset(5)),
];

/// Every input the view answers, in the order the panel lists them.
pub const SHORTCUTS: &[Shortcut] = &[
    Shortcut {
        input: Input::Mouse("drag"),
        what: "orbit (fly: look around)",
    },
    Shortcut {
        input: Input::Mouse("right/middle drag"),
        what: "pan",
    },
    Shortcut {
        input: Input::Mouse("wheel"),
        what: "zoom (fly: step forward)",
    },
    Shortcut {
        input: Input::Press(&[(Key::F, KeyAction::ToggleNavigation)]),
        what: "toggle orbit / fly",
    },
    Shortcut {
        input: Input::Hold {
            minus: Key::S,
            plus: Key::W,
            axis: FlyAxis::Forward,
        },
        what: "fly back, forward",
    },
    Shortcut {
        input: Input::Hold {
            minus: Key::A,
            plus: Key::D,
            axis: FlyAxis::Right,
        },
        what: "fly left, right",
    },
    Shortcut {
        input: Input::Hold {
            minus: Key::Q,
            plus: Key::E,
            axis: FlyAxis::Up,
        },
        what: "fly down, up",
    },
    Shortcut {
        input: Input::Fast,
        what: "fly 4× faster",
    },
    Shortcut {
        input: Input::Press(&[(Key::R, KeyAction::ResetCamera)]),
        what: "reset the camera",
    },
    Shortcut {
        input: Input::Press(PRESETS),
        what: "preset views (+x −x +y −y +z −z)",
    },
    Shortcut {
        input: Input::Press(&[(Key::P, KeyAction::Screenshot)]),
        what: "screenshot",
    },
    Shortcut {
        input: Input::Press(&[(Key::M, KeyAction::SaveMesh)]),
        what: "save the surface as a mesh",
    },
];

impl Shortcut {
    /// The input as the panel writes it: "F", "S W", "1 … 6".
    pub fn label(&self) -> String {
        match self.input {
            Input::Mouse(gesture) => gesture.to_string(),
            Input::Press([(only, _)]) => only.name().to_string(),
            Input::Press(keys) => match (keys.first(), keys.last()) {
                (Some((first, _)), Some((last, _))) => {
                    format!("{} … {}", first.name(), last.name())
                }
                _ => String::new(),
            },
            Input::Hold { minus, plus, .. } => format!("{} {}", minus.name(), plus.name()),
            Input::Fast => "Shift".to_string(),
        }
    }
}

/// The actions of the keys `pressed` says were pressed, in table order.
pub fn pressed_actions(pressed: impl Fn(Key) -> bool) -> Vec<KeyAction> {
    SHORTCUTS
        .iter()
        .filter_map(|s| match s.input {
            Input::Press(keys) => Some(keys),
            _ => None,
        })
        .flatten()
        .filter(|(key, _)| pressed(*key))
        .map(|&(_, action)| action)
        .collect()
}

/// The fly motion of the keys `down` says are held (`fast`: Shift held).
pub fn held_motion(down: impl Fn(Key) -> bool, fast: bool) -> Motion {
    let mut m = Motion {
        fast,
        ..Motion::default()
    };
    for s in SHORTCUTS {
        if let Input::Hold { minus, plus, axis } = s.input {
            let v = f64::from(i32::from(down(plus)) - i32::from(down(minus)));
            match axis {
                FlyAxis::Right => m.right = v,
                FlyAxis::Up => m.up = v,
                FlyAxis::Forward => m.forward = v,
            }
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn keys_of(s: &Shortcut) -> Vec<Key> {
        match s.input {
            Input::Press(keys) => keys.iter().map(|(k, _)| *k).collect(),
            Input::Hold { minus, plus, .. } => vec![minus, plus],
            Input::Mouse(_) | Input::Fast => Vec::new(),
        }
    }

    #[test]
    fn no_key_is_bound_twice_and_every_row_has_a_label() {
        let mut seen = Vec::new();
        for s in SHORTCUTS {
            assert!(!s.label().is_empty() && !s.what.is_empty());
            for k in keys_of(s) {
                assert!(!seen.contains(&k), "{k:?} bound twice");
                seen.push(k);
            }
        }
        // Each fly axis is held by exactly one pair.
        for axis in [FlyAxis::Right, FlyAxis::Up, FlyAxis::Forward] {
            let pairs = SHORTCUTS
                .iter()
                .filter(|s| matches!(s.input, Input::Hold { axis: a, .. } if a == axis))
                .count();
            assert_eq!(pairs, 1, "{axis:?}");
        }
    }

    #[test]
    fn the_panel_lists_what_the_keys_do() {
        let labels: Vec<String> = SHORTCUTS.iter().map(Shortcut::label).collect();
        for want in [
            "F", "S W", "A D", "Q E", "Shift", "R", "1 … 6", "P", "M", "wheel",
        ] {
            assert!(labels.iter().any(|l| l == want), "{want} in {labels:?}");
        }
        // Pressing a listed key dispatches its action.
        assert_eq!(
            pressed_actions(|k| k == Key::Num3),
            vec![KeyAction::Preset(2)]
        );
        assert_eq!(
            pressed_actions(|k| k == Key::F || k == Key::P),
            vec![KeyAction::ToggleNavigation, KeyAction::Screenshot]
        );
        assert_eq!(pressed_actions(|k| k == Key::M), vec![KeyAction::SaveMesh]);
        assert!(pressed_actions(|k| k == Key::X).is_empty());
    }

    #[test]
    fn held_keys_move_along_their_axes() {
        let m = held_motion(|k| k == Key::W || k == Key::A || k == Key::E, true);
        assert_eq!(
            m,
            Motion {
                right: -1.0,
                up: 1.0,
                forward: 1.0,
                fast: true
            }
        );
        // Both keys of an axis cancel.
        let m = held_motion(|k| k == Key::W || k == Key::S, false);
        assert!(m.is_idle());
    }
}
