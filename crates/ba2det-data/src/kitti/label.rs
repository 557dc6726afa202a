//! One KITTI label line: the object record shared by the tracking (`label_02`) and object layouts.

use std::path::Path;

use ba2det_geom::{Box2d, Box3d, Dimensions};
use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::DatasetError;

/// KITTI's value for an unknown 3D field (dimensions and location of objects without 3D labels).
pub const UNKNOWN_3D: f64 = -1000.0;
/// KITTI's value for an unknown angle (`alpha`, `rotation_y`).
pub const UNKNOWN_ANGLE: f64 = -10.0;

/// Column names of an object label line, in file order (the tracking layout puts `frame` and `track_id` first).
///
/// Parse errors name the column with these strings.
pub const OBJECT_COLUMNS: [&str; 16] = [
    "type",
    "truncated",
    "occluded",
    "alpha",
    "bbox_left",
    "bbox_top",
    "bbox_right",
    "bbox_bottom",
    "height",
    "width",
    "length",
    "x",
    "y",
    "z",
    "rotation_y",
    "score",
];

/// Number of fields of an object label line without the optional score.
pub const OBJECT_FIELDS: usize = 15;

/// Object class as written in the `type` column: KITTI's classes, or any other name (the open set).
///
/// A class name outside KITTI's list ([`ObjectClass::Other`]) is one word: an ASCII upper-case letter, then
/// letters, digits, `_` or `-` (`Object`, `Bus`, `Traffic_cone`). The upper-case start keeps KITTI's spelling
/// and catches `car` for `Car`. In JSON and TOML a class is its label-file string.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ObjectClass {
    /// `Car`.
    Car,
    /// `Van`.
    Van,
    /// `Truck`.
    Truck,
    /// `Pedestrian`.
    Pedestrian,
    /// `Person_sitting` (KITTI spelling).
    PersonSitting,
    /// `Cyclist`.
    Cyclist,
    /// `Tram`.
    Tram,
    /// `Misc`.
    Misc,
    /// `DontCare`: a region whose objects are not labelled; detections there count neither way.
    DontCare,
    /// Any other class, by its name (e.g. `Object` for class-agnostic 2D boxes); see [`ObjectClass::parse`].
    Other(String),
}

impl ObjectClass {
    /// KITTI's classes, in KITTI's order (the open-set [`ObjectClass::Other`] is not among them).
    pub const ALL: [ObjectClass; 9] = [
        Self::Car,
        Self::Van,
        Self::Truck,
        Self::Pedestrian,
        Self::PersonSitting,
        Self::Cyclist,
        Self::Tram,
        Self::Misc,
        Self::DontCare,
    ];

    /// The string in the label file.
    pub fn as_str(&self) -> &str {
        match self {
            Self::Car => "Car",
            Self::Van => "Van",
            Self::Truck => "Truck",
            Self::Pedestrian => "Pedestrian",
            Self::PersonSitting => "Person_sitting",
            Self::Cyclist => "Cyclist",
            Self::Tram => "Tram",
            Self::Misc => "Misc",
            Self::DontCare => "DontCare",
            Self::Other(name) => name,
        }
    }

    /// Parses the label-file string: KITTI's names (case-sensitive, as KITTI writes them; `Person` is accepted
    /// for `Person_sitting` as in some KITTI tracking files), or any other valid class name as
    /// [`ObjectClass::Other`]; `None` for a string that is no class name ([`ObjectClass::name_error`] says why).
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "Car" => Self::Car,
            "Van" => Self::Van,
            "Truck" => Self::Truck,
            "Pedestrian" => Self::Pedestrian,
            "Person_sitting" | "Person" => Self::PersonSitting,
            "Cyclist" => Self::Cyclist,
            "Tram" => Self::Tram,
            "Misc" => Self::Misc,
            "DontCare" => Self::DontCare,
            _ if Self::name_error(s).is_none() => Self::Other(s.to_string()),
            _ => return None,
        })
    }

    /// Why `s` is no class name (`None` when it is one): the message quotes `s` and states the rule.
    pub fn name_error(s: &str) -> Option<String> {
        let mut chars = s.chars();
        let starts_upper = chars.next().is_some_and(|c| c.is_ascii_uppercase());
        let rest_ok = chars.all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if starts_upper && rest_ok {
            return None;
        }
        let kitti: Vec<&str> = Self::ALL.iter().map(|c| c.as_str()).collect();
        Some(format!(
            "{s:?} is no class name: one of KITTI's ({}) or any other word that starts with an upper-case letter \
             and holds only letters, digits, '_' and '-' (e.g. \"Object\")",
            kitti.join(", ")
        ))
    }

    /// Whether this is one of KITTI's classes (not [`ObjectClass::Other`]).
    pub fn is_kitti(&self) -> bool {
        !matches!(self, Self::Other(_))
    }
}

impl std::fmt::Display for ObjectClass {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl Serialize for ObjectClass {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.as_str())
    }
}

impl<'de> Deserialize<'de> for ObjectClass {
    /// The label-file string; `PersonSitting` (how the derived format wrote it) is read too.
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let s = String::deserialize(deserializer)?;
        if s == "PersonSitting" {
            return Ok(Self::PersonSitting);
        }
        Self::parse(&s).ok_or_else(|| {
            serde::de::Error::custom(Self::name_error(&s).unwrap_or_else(|| format!("bad class {s:?}")))
        })
    }
}

/// One labelled (or detected) object in one frame.
///
/// The 3D fields are in the rectified reference camera frame of that frame (see [`ba2det_geom::camera`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KittiObject {
    /// Class.
    pub class: ObjectClass,
    /// Fraction of the object outside the image, 0–1 (tracking files use 0/1/2 levels; kept as read).
    pub truncated: f64,
    /// Occlusion level: 0 fully visible, 1 partly, 2 largely occluded, 3 unknown.
    pub occluded: i32,
    /// Observation angle, radians ([`UNKNOWN_ANGLE`] when unknown).
    pub alpha: f64,
    /// 2D box in pixels.
    pub bbox: Box2d,
    /// Dimensions (h, w, l), metres ([`UNKNOWN_3D`] when unknown).
    pub dimensions: Dimensions,
    /// Bottom-centre location, metres ([`UNKNOWN_3D`] when unknown).
    pub location: Point3<f64>,
    /// Yaw about the camera y axis, radians ([`UNKNOWN_ANGLE`] when unknown).
    pub rotation_y: f64,
    /// Detection score; `None` for ground truth.
    pub score: Option<f64>,
}

impl KittiObject {
    /// A 2D-only object: 3D fields set to KITTI's unknown values.
    pub fn new_2d(class: ObjectClass, bbox: Box2d) -> Self {
        Self {
            class,
            truncated: 0.0,
            occluded: 0,
            alpha: UNKNOWN_ANGLE,
            bbox,
            dimensions: Dimensions::new(UNKNOWN_3D, UNKNOWN_3D, UNKNOWN_3D),
            location: Point3::new(UNKNOWN_3D, UNKNOWN_3D, UNKNOWN_3D),
            rotation_y: UNKNOWN_ANGLE,
            score: None,
        }
    }

    /// An object with a 3D box; `alpha` is derived from the box.
    pub fn new_3d(class: ObjectClass, bbox: Box2d, box3d: &Box3d) -> Self {
        Self {
            class,
            truncated: 0.0,
            occluded: 0,
            alpha: box3d.alpha(),
            bbox,
            dimensions: box3d.dimensions,
            location: box3d.bottom_center,
            rotation_y: box3d.yaw,
            score: None,
        }
    }

    /// Whether the 3D fields hold a box (not KITTI's −1000 / −10 "unknown" values, positive size).
    pub fn has_3d(&self) -> bool {
        let d = &self.dimensions;
        let unknown = |v: f64| (v - UNKNOWN_3D).abs() < 1e-6;
        !(unknown(d.height) || unknown(d.width) || unknown(d.length) || unknown(self.location.x))
            && d.height > 0.0
            && d.width > 0.0
            && d.length > 0.0
            && (self.rotation_y - UNKNOWN_ANGLE).abs() > 1e-6
    }

    /// The 3D box, when [`KittiObject::has_3d`].
    pub fn box3d(&self) -> Option<Box3d> {
        self.has_3d()
            .then(|| Box3d::new(self.location, self.dimensions, self.rotation_y))
    }

    /// The object-label fields from `type` on, formatted with `decimals` decimals (KITTI object files use 2,
    /// tracking files 6; the truncation of tracking files is an integer level and written as one).
    fn fields(&self, decimals: usize) -> String {
        let b = &self.bbox;
        let d = &self.dimensions;
        let l = &self.location;
        let truncated = if decimals > 2 && self.truncated.fract() == 0.0 {
            format!("{}", self.truncated as i64)
        } else {
            format!("{:.2}", self.truncated)
        };
        let values = [
            self.alpha,
            b.x1,
            b.y1,
            b.x2,
            b.y2,
            d.height,
            d.width,
            d.length,
            l.x,
            l.y,
            l.z,
            self.rotation_y,
        ];
        let mut s = format!("{} {} {}", self.class, truncated, self.occluded);
        for v in values {
            s.push_str(&format!(" {v:.decimals$}"));
        }
        if let Some(score) = self.score {
            s.push_str(&format!(" {score:.6}"));
        }
        s
    }

    /// The line of a KITTI object label file (`type truncated occluded alpha bbox dims location ry [score]`).
    pub fn to_object_line(&self) -> String {
        self.fields(2)
    }

    /// Parses the object fields of one label line (`type` … `rotation_y` and an optional `score`: 15 or 16
    /// whitespace-separated fields, as [`str::split_whitespace`] gives them).
    ///
    /// `path` and `line` (1-based) only label errors; `first_column` is the 1-based column of `fields[0]` in the
    /// line (1 for object files, 3 for tracking files) and is quoted in count errors.
    ///
    /// # Errors
    /// [`DatasetError::Parse`] naming the column ([`OBJECT_COLUMNS`]) and the offending text: a missing field,
    /// an extra field, a `type` that is no class name ([`ObjectClass::name_error`]), a non-integer `occluded`, or a number that does not parse or is not
    /// finite.
    pub fn parse_object_fields(
        fields: &[&str],
        path: &Path,
        line: usize,
        first_column: usize,
    ) -> Result<Self, DatasetError> {
        if fields.len() < OBJECT_FIELDS {
            let missing = OBJECT_COLUMNS[fields.len()];
            return Err(DatasetError::parse(
                path,
                line,
                missing,
                format!(
                    "missing: the line has {} fields, expected {} or {} (the last one the optional score)",
                    fields.len() + first_column - 1,
                    OBJECT_FIELDS + first_column - 1,
                    OBJECT_FIELDS + first_column,
                ),
            ));
        }
        if fields.len() > OBJECT_FIELDS + 1 {
            return Err(DatasetError::parse(
                path,
                line,
                "field count",
                format!(
                    "the line has {} fields, expected {} or {}; first extra field {:?}",
                    fields.len() + first_column - 1,
                    OBJECT_FIELDS + first_column - 1,
                    OBJECT_FIELDS + first_column,
                    fields[OBJECT_FIELDS + 1],
                ),
            ));
        }
        let class = ObjectClass::parse(fields[0]).ok_or_else(|| {
            DatasetError::parse(
                path,
                line,
                OBJECT_COLUMNS[0],
                ObjectClass::name_error(fields[0]).unwrap_or_else(|| format!("bad class {:?}", fields[0])),
            )
        })?;
        let number = |i: usize| parse_finite(fields[i], path, line, OBJECT_COLUMNS[i]);
        let occluded = fields[2].parse::<i32>().map_err(|_| {
            DatasetError::parse(
                path,
                line,
                OBJECT_COLUMNS[2],
                format!("{:?} is not an integer", fields[2]),
            )
        })?;
        let score = if fields.len() > OBJECT_FIELDS {
            Some(number(OBJECT_FIELDS)?)
        } else {
            None
        };
        Ok(Self {
            class,
            truncated: number(1)?,
            occluded,
            alpha: number(3)?,
            bbox: Box2d::new(number(4)?, number(5)?, number(6)?, number(7)?),
            dimensions: Dimensions::new(number(8)?, number(9)?, number(10)?),
            location: Point3::new(number(11)?, number(12)?, number(13)?),
            rotation_y: number(14)?,
            score,
        })
    }

    /// Parses one line of a KITTI object label file (see [`KittiObject::parse_object_fields`]).
    ///
    /// # Errors
    /// As [`KittiObject::parse_object_fields`].
    pub fn parse_object_line(text: &str, path: &Path, line: usize) -> Result<Self, DatasetError> {
        let fields: Vec<&str> = text.split_whitespace().collect();
        Self::parse_object_fields(&fields, path, line, 1)
    }
}

/// Parses a finite `f64`, or a [`DatasetError::Parse`] naming `field` and the text.
pub(crate) fn parse_finite(text: &str, path: &Path, line: usize, field: &str) -> Result<f64, DatasetError> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(DatasetError::parse(
            path,
            line,
            field,
            format!("{text:?} is not a finite number"),
        )),
        Err(_) => Err(DatasetError::parse(
            path,
            line,
            field,
            format!("{text:?} is not a number"),
        )),
    }
}

/// One line of a KITTI tracking label file (`label_02/SSSS.txt`): an object with its frame and track id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackedObject {
    /// Frame index within the sequence.
    pub frame: u32,
    /// Track id, unique within the sequence; −1 for `DontCare` regions.
    pub track_id: i64,
    /// The object record.
    pub object: KittiObject,
}

impl TrackedObject {
    /// The line of a KITTI tracking label file (`frame track_id type … [score]`).
    pub fn to_tracking_line(&self) -> String {
        format!("{} {} {}", self.frame, self.track_id, self.object.fields(6))
    }

    /// Parses one line of a KITTI tracking label file: `frame track_id` then the object fields (17 or 18
    /// fields in all).
    ///
    /// # Errors
    /// [`DatasetError::Parse`] naming the column (`frame`, `track_id` or one of [`OBJECT_COLUMNS`]) and the
    /// offending text.
    pub fn parse_tracking_line(text: &str, path: &Path, line: usize) -> Result<Self, DatasetError> {
        let fields: Vec<&str> = text.split_whitespace().collect();
        let (Some(frame), Some(track_id)) = (fields.first(), fields.get(1)) else {
            let missing = if fields.is_empty() { "frame" } else { "track_id" };
            return Err(DatasetError::parse(
                path,
                line,
                missing,
                format!("missing: the line has {} fields, expected 17 or 18", fields.len()),
            ));
        };
        let frame = frame.parse::<u32>().map_err(|_| {
            DatasetError::parse(
                path,
                line,
                "frame",
                format!("{frame:?} is not a non-negative integer"),
            )
        })?;
        let track_id = track_id.parse::<i64>().map_err(|_| {
            DatasetError::parse(path, line, "track_id", format!("{track_id:?} is not an integer"))
        })?;
        let object = KittiObject::parse_object_fields(&fields[2..], path, line, 3)?;
        Ok(Self {
            frame,
            track_id,
            object,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn class_names_outside_kitti_parse_as_open_set_classes_and_round_trip() {
        for name in ["Object", "Bus", "Traffic_cone", "E-scooter", "X2"] {
            let class = ObjectClass::parse(name).unwrap();
            assert_eq!(class, ObjectClass::Other(name.to_string()));
            assert!(!class.is_kitti());
            assert_eq!(class.as_str(), name);
            let json = serde_json::to_string(&class).unwrap();
            assert_eq!(json, format!("{name:?}"));
            assert_eq!(serde_json::from_str::<ObjectClass>(&json).unwrap(), class);
        }
        for class in ObjectClass::ALL {
            assert!(class.is_kitti());
            assert_eq!(ObjectClass::parse(class.as_str()), Some(class.clone()));
            let json = serde_json::to_string(&class).unwrap();
            assert_eq!(serde_json::from_str::<ObjectClass>(&json).unwrap(), class);
        }
        // The derived format wrote `PersonSitting`; it still reads.
        assert_eq!(
            serde_json::from_str::<ObjectClass>("\"PersonSitting\"").unwrap(),
            ObjectClass::PersonSitting
        );
    }

    #[test]
    fn strings_that_are_no_class_name_are_refused_with_the_rule() {
        for bad in ["car", "", "3d", "Big car", "Car!", "_Car"] {
            assert_eq!(ObjectClass::parse(bad), None, "{bad:?}");
            let reason = ObjectClass::name_error(bad).unwrap();
            assert!(
                reason.contains(&format!("{bad:?}")) && reason.contains("upper-case"),
                "{reason}"
            );
        }
        let err = serde_json::from_str::<ObjectClass>("\"van\"")
            .unwrap_err()
            .to_string();
        assert!(err.contains("\"van\" is no class name"), "{err}");
    }
}
