//! The angle units a report can be shown in (an installation's `display_angle_unit`) and an
//! acceptance tolerance can be given in. Flight documents keep their own, smaller set
//! (`flight::AngleUnit`); the analysis works in radians and converts only at the edge.

use serde::{Deserialize, Serialize};

use crate::flight::AngleUnit;

/// An angle unit of reports and tolerances.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum DisplayUnit {
    /// Gon (grad), the seed paper's unit.
    #[default]
    Gon,
    Deg,
    Rad,
    /// 10⁻³ gon.
    Mgon,
    /// 10⁻³ degree.
    Mdeg,
    /// Arc second, 1/3600 degree.
    Arcsec,
}

impl DisplayUnit {
    /// Every unit, in the order the API lists them.
    pub const ALL: [DisplayUnit; 6] = [
        Self::Gon,
        Self::Deg,
        Self::Rad,
        Self::Mgon,
        Self::Mdeg,
        Self::Arcsec,
    ];

    /// Radians per unit.
    pub fn to_rad(self) -> f64 {
        use std::f64::consts::PI;
        match self {
            Self::Gon => PI / 200.0,
            Self::Deg => PI / 180.0,
            Self::Rad => 1.0,
            Self::Mgon => PI / 200_000.0,
            Self::Mdeg => PI / 180_000.0,
            Self::Arcsec => PI / 648_000.0,
        }
    }

    pub fn from_rad(self, rad: f64) -> f64 {
        rad / self.to_rad()
    }

    /// The name used in JSON, CSV headers and messages.
    pub fn name(self) -> &'static str {
        match self {
            Self::Gon => "gon",
            Self::Deg => "deg",
            Self::Rad => "rad",
            Self::Mgon => "mgon",
            Self::Mdeg => "mdeg",
            Self::Arcsec => "arcsec",
        }
    }

    /// The unit of `name` ([`Self::name`]); `None` for anything else.
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|u| u.name() == name)
    }

    /// Decimals that show a boresight angle (~0.01 gon) to about 0.1 µrad.
    pub(crate) fn decimals(self) -> usize {
        match self {
            Self::Gon | Self::Deg => 5,
            Self::Rad => 7,
            Self::Mgon | Self::Mdeg | Self::Arcsec => 2,
        }
    }
}

impl From<AngleUnit> for DisplayUnit {
    fn from(unit: AngleUnit) -> Self {
        match unit {
            AngleUnit::Gon => Self::Gon,
            AngleUnit::Deg => Self::Deg,
            AngleUnit::Rad => Self::Rad,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units_agree_with_the_flight_units_and_each_other() {
        for u in [AngleUnit::Gon, AngleUnit::Deg, AngleUnit::Rad] {
            assert_eq!(DisplayUnit::from(u).to_rad(), u.to_rad());
            assert_eq!(DisplayUnit::from(u).name(), u.name());
        }
        // 1 gon = 1000 mgon = 0.9° = 3240″.
        let gon = DisplayUnit::Gon.to_rad();
        assert!((DisplayUnit::Mgon.from_rad(gon) - 1000.0).abs() < 1e-9);
        assert!((DisplayUnit::Deg.from_rad(gon) - 0.9).abs() < 1e-12);
        assert!((DisplayUnit::Mdeg.from_rad(gon) - 900.0).abs() < 1e-9);
        assert!((DisplayUnit::Arcsec.from_rad(gon) - 3240.0).abs() < 1e-9);
        for u in DisplayUnit::ALL {
            assert_eq!(DisplayUnit::parse(u.name()), Some(u));
            let json = serde_json::to_string(&u).unwrap();
            assert_eq!(json, format!("\"{}\"", u.name()));
        }
        assert_eq!(DisplayUnit::parse("grad"), None);
    }
}
