//! Road-user classes: what vibe detects, tracks and learns, with the physical defaults each needs.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// The road users vibe tracks. Motorcycles are counted with bicycles as two-wheelers: both are
/// narrow, ridden, and move between pedestrian and car speeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[repr(u8)]
pub enum RoadUserClass {
    Car = 0,
    Bus = 1,
    Truck = 2,
    Pedestrian = 3,
    Bicycle = 4,
}

impl RoadUserClass {
    /// Every class, in code order.
    pub const ALL: [RoadUserClass; 5] = [Self::Car, Self::Bus, Self::Truck, Self::Pedestrian, Self::Bicycle];

    /// The name written in files (`agent_type` in trajectory CSV).
    pub const fn name(self) -> &'static str {
        match self {
            Self::Car => "car",
            Self::Bus => "bus",
            Self::Truck => "truck",
            Self::Pedestrian => "pedestrian",
            Self::Bicycle => "bicycle",
        }
    }

    /// Small integer code (the class column of vibe's MOTChallenge files, message layouts).
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The class of a code written by [`code`](Self::code).
    pub const fn from_code(code: i64) -> Option<Self> {
        match code {
            0 => Some(Self::Car),
            1 => Some(Self::Bus),
            2 => Some(Self::Truck),
            3 => Some(Self::Pedestrian),
            4 => Some(Self::Bicycle),
            _ => None,
        }
    }

    /// Typical height of the object in metres: the paper's class-dependent height, used when a
    /// box is mapped to the ground through its centre at half this height
    /// (`vibe_calib::BoxAnchor::CentreAtHalfHeight`; the default anchor is the box's bottom
    /// centre on the ground, which measured better on PETS09-S2L1 — see BENCHMARKS.md).
    pub const fn height_m(self) -> f64 {
        match self {
            Self::Car => 1.5,
            Self::Bus => 3.2,
            Self::Truck => 3.0,
            Self::Pedestrian => 1.7,
            Self::Bicycle => 1.7,
        }
    }

    /// Default footprint (length, width) in metres, written to trajectory files when the
    /// tracker has no better estimate.
    pub const fn footprint_m(self) -> (f64, f64) {
        match self {
            Self::Car => (4.5, 1.8),
            Self::Bus => (12.0, 2.55),
            Self::Truck => (8.0, 2.5),
            Self::Pedestrian => (0.5, 0.5),
            Self::Bicycle => (1.8, 0.6),
        }
    }

    /// Whether the class is a vehicle that policies drive (cars, buses, trucks).
    pub const fn is_vehicle(self) -> bool {
        matches!(self, Self::Car | Self::Bus | Self::Truck)
    }

    /// Our class for a COCO class index (as in ../shared/models/coco_classes.txt), if it is a
    /// road user: person 0, bicycle 1, car 2, motorcycle 3, bus 5, truck 7.
    pub const fn from_coco(index: usize) -> Option<Self> {
        match index {
            0 => Some(Self::Pedestrian),
            1 | 3 => Some(Self::Bicycle),
            2 => Some(Self::Car),
            5 => Some(Self::Bus),
            7 => Some(Self::Truck),
            _ => None,
        }
    }
}

impl fmt::Display for RoadUserClass {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An `agent_type` that is not one of ours.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown agent type {0:?} (expected car, bus, truck, pedestrian or bicycle)")]
pub struct UnknownClass(pub String);

impl FromStr for RoadUserClass {
    type Err = UnknownClass;

    /// Accepts our names and the INTERACTION dataset's (`pedestrian/bicycle` is read as a
    /// pedestrian, `truck_bus` as a truck), case-insensitively; `motorcycle` is a two-wheeler.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "car" => Ok(Self::Car),
            "bus" => Ok(Self::Bus),
            "truck" | "truck_bus" => Ok(Self::Truck),
            "pedestrian" | "person" | "pedestrian/bicycle" => Ok(Self::Pedestrian),
            "bicycle" | "cyclist" | "motorcycle" | "two_wheeler" => Ok(Self::Bicycle),
            _ => Err(UnknownClass(s.to_string())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_codes_round_trip() {
        for c in RoadUserClass::ALL {
            assert_eq!(c.name().parse::<RoadUserClass>().unwrap(), c);
            assert_eq!(RoadUserClass::from_code(c.code() as i64), Some(c));
        }
        assert!("tram".parse::<RoadUserClass>().is_err());
        assert_eq!(RoadUserClass::from_code(-1), None);
    }

    #[test]
    fn coco_mapping() {
        assert_eq!(RoadUserClass::from_coco(2), Some(RoadUserClass::Car));
        assert_eq!(RoadUserClass::from_coco(3), Some(RoadUserClass::Bicycle));
        assert_eq!(RoadUserClass::from_coco(4), None); // airplane
    }
}
