//! The 40 Matterport3D `mpcat40` categories used as map channels.
//!
//! Channel `c` of a semantic map is the mpcat40 category with index `c + 1` in the official
//! `mpcat40.tsv` (whose index 0 is `void` and 41 is `unlabeled`): `wall` is channel 0 and
//! `misc` channel 39. Channel 40 ([`UNKNOWN_CHANNEL`]) means "not observed". This matches the
//! paper's 41-channel maps (N = 40 categories + 1 unknown).

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Number of object categories (map channels 0..40).
pub const NUM_CATEGORIES: usize = 40;
/// Map channel that marks unobserved cells.
pub const UNKNOWN_CHANNEL: usize = 40;
/// Total number of map channels (40 categories + unknown).
pub const NUM_CHANNELS: usize = 41;

macro_rules! categories {
    ($( $variant:ident = $idx:expr, $name:expr, $rgb:expr; )*) => {
        /// One mpcat40 category; the discriminant is the map channel.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
        #[serde(rename_all = "snake_case")]
        #[repr(u8)]
        pub enum Category {
            $(
                #[doc = concat!("mpcat40 `", $name, "`.")]
                $variant = $idx,
            )*
        }

        impl Category {
            /// All 40 categories in channel order.
            pub const ALL: [Category; NUM_CATEGORIES] = [$(Category::$variant,)*];

            /// The mpcat40 name (`"chest_of_drawers"`, `"tv_monitor"`, …).
            pub fn name(self) -> &'static str {
                match self { $(Category::$variant => $name,)* }
            }

            /// Display colour of the category (sRGB), the mpcat40 palette.
            pub fn color(self) -> [u8; 3] {
                match self { $(Category::$variant => $rgb,)* }
            }
        }
    };
}

categories! {
    Wall = 0, "wall", [174, 199, 232];
    Floor = 1, "floor", [112, 128, 144];
    Chair = 2, "chair", [152, 223, 138];
    Door = 3, "door", [197, 176, 213];
    Table = 4, "table", [255, 127, 14];
    Picture = 5, "picture", [214, 39, 40];
    Cabinet = 6, "cabinet", [31, 119, 180];
    Cushion = 7, "cushion", [188, 189, 34];
    Window = 8, "window", [255, 152, 150];
    Sofa = 9, "sofa", [44, 160, 44];
    Bed = 10, "bed", [227, 119, 194];
    Curtain = 11, "curtain", [222, 158, 214];
    ChestOfDrawers = 12, "chest_of_drawers", [148, 103, 189];
    Plant = 13, "plant", [140, 162, 82];
    Sink = 14, "sink", [132, 60, 57];
    Stairs = 15, "stairs", [158, 154, 200];
    Ceiling = 16, "ceiling", [231, 150, 156];
    Toilet = 17, "toilet", [99, 121, 57];
    Stool = 18, "stool", [140, 86, 75];
    Towel = 19, "towel", [219, 219, 141];
    Mirror = 20, "mirror", [214, 97, 107];
    TvMonitor = 21, "tv_monitor", [206, 219, 156];
    Shower = 22, "shower", [231, 186, 82];
    Column = 23, "column", [57, 59, 121];
    Bathtub = 24, "bathtub", [165, 81, 148];
    Counter = 25, "counter", [173, 73, 74];
    Fireplace = 26, "fireplace", [181, 207, 107];
    Lighting = 27, "lighting", [82, 84, 163];
    Beam = 28, "beam", [189, 158, 57];
    Railing = 29, "railing", [196, 156, 148];
    Shelving = 30, "shelving", [247, 182, 210];
    Blinds = 31, "blinds", [107, 110, 207];
    GymEquipment = 32, "gym_equipment", [255, 187, 120];
    Seating = 33, "seating", [199, 199, 199];
    BoardPanel = 34, "board_panel", [140, 109, 49];
    Furniture = 35, "furniture", [231, 203, 148];
    Appliances = 36, "appliances", [206, 109, 189];
    Clothes = 37, "clothes", [23, 190, 207];
    Objects = 38, "objects", [127, 127, 127];
    Misc = 39, "misc", [196, 196, 148];
}

/// Colour used for the unknown channel (unobserved cells) in pictures.
pub const UNKNOWN_COLOR: [u8; 3] = [255, 255, 255];

/// The seven ObjectNav targets of the paper, in the paper's table order.
pub const TARGETS: [Category; 7] = [
    Category::Bed,
    Category::Counter,
    Category::Shower,
    Category::Sink,
    Category::Sofa,
    Category::Table,
    Category::Toilet,
];

impl Category {
    /// Map channel of this category (0..40).
    pub fn channel(self) -> usize {
        self as usize
    }

    /// Category of a map channel, `None` for the unknown channel or out of range.
    pub fn from_channel(channel: usize) -> Option<Category> {
        Category::ALL.get(channel).copied()
    }

    /// Whether the paper projects this category into the top-down map (ceiling and misc are not).
    pub fn is_projected(self) -> bool {
        !matches!(self, Category::Ceiling | Category::Misc)
    }

    /// Whether this is one of the seven ObjectNav targets.
    pub fn is_target(self) -> bool {
        TARGETS.contains(&self)
    }

    /// Index of this category in [`TARGETS`], if it is a target.
    pub fn target_index(self) -> Option<usize> {
        TARGETS.iter().position(|&t| t == self)
    }
}

impl fmt::Display for Category {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Error for a category name that is not one of the mpcat40 names.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown mpcat40 category '{0}' (expected one of wall, floor, chair, … misc)")]
pub struct UnknownCategory(pub String);

impl FromStr for Category {
    type Err = UnknownCategory;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let key = s.trim().to_ascii_lowercase().replace([' ', '-'], "_");
        Category::ALL
            .iter()
            .copied()
            .find(|c| c.name() == key)
            .ok_or_else(|| UnknownCategory(s.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn channels_are_dense_and_named() {
        for (i, c) in Category::ALL.iter().enumerate() {
            assert_eq!(c.channel(), i);
            assert_eq!(Category::from_channel(i), Some(*c));
            assert_eq!(c.name().parse::<Category>().unwrap(), *c);
        }
        assert_eq!(Category::from_channel(UNKNOWN_CHANNEL), None);
        assert_eq!(Category::Wall.channel(), 0);
        assert_eq!(Category::Misc.channel(), 39);
    }

    #[test]
    fn targets_and_projection() {
        assert_eq!(TARGETS.len(), 7);
        assert!(TARGETS.iter().all(|t| t.is_target() && t.is_projected()));
        assert!(!Category::Ceiling.is_projected());
        assert!(!Category::Misc.is_projected());
        assert!("Chest of drawers".parse::<Category>().is_ok());
        assert!("spaceship".parse::<Category>().is_err());
    }
}
