//! Autopilot flavours and their flight modes: ArduPilot (ArduCopter custom modes) and PX4
//! (main/sub modes packed into `custom_mode`, as PX4's `px4_custom_mode.h` defines them).

use mavlink::dialects::ardupilotmega::{CopterMode, MavAutopilot, MavComponent};

/// The flight controller's component id (MAV_COMP_ID_AUTOPILOT1).
pub const AUTOPILOT_COMPONENT: u8 = MavComponent::MAV_COMP_ID_AUTOPILOT1 as u8;

/// Which flight stack is on the other end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flavour {
    /// ArduPilot (ArduCopter).
    ArduPilot,
    /// PX4.
    Px4,
}

/// PX4 main modes (px4_custom_mode.h).
const PX4_MAIN_AUTO: u32 = 4;
const PX4_MAIN_OFFBOARD: u32 = 6;
/// PX4 AUTO sub modes.
const PX4_SUB_LOITER: u32 = 3;
const PX4_SUB_RTL: u32 = 5;
const PX4_SUB_LAND: u32 = 6;

fn px4(main: u32, sub: u32) -> u32 {
    (main << 16) | (sub << 24)
}

impl Flavour {
    /// From a HEARTBEAT's autopilot field; `None` for anything that is not a flight stack.
    pub fn from_autopilot(a: MavAutopilot) -> Option<Self> {
        match a {
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => Some(Flavour::ArduPilot),
            MavAutopilot::MAV_AUTOPILOT_PX4 => Some(Flavour::Px4),
            _ => None,
        }
    }

    /// The mode in which the autopilot flies the companion's setpoints
    /// (ArduCopter GUIDED, PX4 OFFBOARD).
    pub fn offboard_mode(self) -> u32 {
        match self {
            Flavour::ArduPilot => CopterMode::COPTER_MODE_GUIDED as u32,
            Flavour::Px4 => px4(PX4_MAIN_OFFBOARD, 0),
        }
    }

    /// Position hold without the companion (ArduCopter LOITER, PX4 AUTO.LOITER).
    pub fn hold_mode(self) -> u32 {
        match self {
            Flavour::ArduPilot => CopterMode::COPTER_MODE_LOITER as u32,
            Flavour::Px4 => px4(PX4_MAIN_AUTO, PX4_SUB_LOITER),
        }
    }

    /// Return to launch.
    pub fn rtl_mode(self) -> u32 {
        match self {
            Flavour::ArduPilot => CopterMode::COPTER_MODE_RTL as u32,
            Flavour::Px4 => px4(PX4_MAIN_AUTO, PX4_SUB_RTL),
        }
    }

    /// Land here.
    pub fn land_mode(self) -> u32 {
        match self {
            Flavour::ArduPilot => CopterMode::COPTER_MODE_LAND as u32,
            Flavour::Px4 => px4(PX4_MAIN_AUTO, PX4_SUB_LAND),
        }
    }

    /// Whether `custom_mode` is the mode that flies the companion's setpoints.
    pub fn is_offboard(self, custom_mode: u32) -> bool {
        match self {
            Flavour::ArduPilot => custom_mode == self.offboard_mode(),
            Flavour::Px4 => (custom_mode >> 16) & 0xFF == PX4_MAIN_OFFBOARD,
        }
    }

    /// MAV_CMD_DO_SET_MODE param2 and param3 for `custom_mode` (param1 is
    /// MAV_MODE_FLAG_CUSTOM_MODE_ENABLED).
    pub fn set_mode_params(self, custom_mode: u32) -> (f32, f32) {
        match self {
            Flavour::ArduPilot => (custom_mode as f32, 0.0),
            Flavour::Px4 => (
                ((custom_mode >> 16) & 0xFF) as f32,
                ((custom_mode >> 24) & 0xFF) as f32,
            ),
        }
    }

    /// Inverse of [`Flavour::set_mode_params`].
    pub fn mode_from_params(self, p2: f32, p3: f32) -> u32 {
        match self {
            Flavour::ArduPilot => p2 as u32,
            Flavour::Px4 => px4(p2 as u32, p3 as u32),
        }
    }

    /// A readable mode name for logs and STATUSTEXT.
    pub fn mode_name(self, custom_mode: u32) -> String {
        match self {
            Flavour::ArduPilot => {
                let name = match custom_mode {
                    0 => "STABILIZE",
                    2 => "ALT_HOLD",
                    3 => "AUTO",
                    4 => "GUIDED",
                    5 => "LOITER",
                    6 => "RTL",
                    9 => "LAND",
                    16 => "POSHOLD",
                    17 => "BRAKE",
                    _ => return format!("MODE{custom_mode}"),
                };
                name.to_string()
            }
            Flavour::Px4 => {
                let (main, sub) = ((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF);
                match (main, sub) {
                    (1, _) => "MANUAL".into(),
                    (2, _) => "ALTCTL".into(),
                    (3, _) => "POSCTL".into(),
                    (4, 3) => "AUTO.LOITER".into(),
                    (4, 5) => "AUTO.RTL".into(),
                    (4, 6) => "AUTO.LAND".into(),
                    (4, s) => format!("AUTO.{s}"),
                    (6, _) => "OFFBOARD".into(),
                    (7, _) => "STABILIZED".into(),
                    (m, s) => format!("PX4 {m}.{s}"),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modes_round_trip_through_set_mode_params() {
        for f in [Flavour::ArduPilot, Flavour::Px4] {
            for m in [
                f.offboard_mode(),
                f.hold_mode(),
                f.rtl_mode(),
                f.land_mode(),
            ] {
                let (p2, p3) = f.set_mode_params(m);
                assert_eq!(f.mode_from_params(p2, p3), m);
            }
            assert!(f.is_offboard(f.offboard_mode()));
            assert!(!f.is_offboard(f.hold_mode()));
        }
        assert_eq!(Flavour::ArduPilot.offboard_mode(), 4);
        assert_eq!(
            Flavour::Px4.mode_name(Flavour::Px4.offboard_mode()),
            "OFFBOARD"
        );
        assert_eq!(Flavour::ArduPilot.mode_name(5), "LOITER");
    }
}
