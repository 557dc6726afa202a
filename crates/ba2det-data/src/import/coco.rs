//! COCO-style JSON: `images` (`id`, `file_name`), `annotations` (`image_id`, `category_id`, `bbox` =
//! `[left, top, width, height]`, optional `track_id`) and `categories` (`id`, `name`).
//!
//! An image's frame index is the position of its `file_name` in the image folder (sorted by name); an
//! annotation without `track_id` gets −1 (the stages link such boxes with their IoU tracker). A category maps
//! to a KITTI class by name, case-insensitively (`car`, `van`, `truck`, `pedestrian`, `cyclist`, `tram`, …;
//! also COCO's `person` → `Pedestrian` and `bicycle` → `Cyclist`); boxes of other categories are skipped and
//! counted. Syntax errors name the file, line and column; content errors name the file, the line and the
//! annotation or image (serde_json does not keep positions of values, so the line is found as the line of the
//! entry's `"id"` field in the text when it has one).

use std::collections::HashMap;
use std::path::Path;

use ba2det_geom::Box2d;
use serde::Deserialize;

use super::ImportedBox;
use crate::DatasetError;
use crate::kitti::ObjectClass;

#[derive(Debug, Deserialize)]
struct CocoFile {
    images: Vec<CocoImage>,
    annotations: Vec<CocoAnnotation>,
    #[serde(default)]
    categories: Vec<CocoCategory>,
}

#[derive(Debug, Deserialize)]
struct CocoImage {
    id: i64,
    file_name: String,
}

#[derive(Debug, Deserialize)]
struct CocoAnnotation {
    #[serde(default)]
    id: Option<i64>,
    image_id: i64,
    #[serde(default)]
    category_id: Option<i64>,
    bbox: Vec<f64>,
    #[serde(default)]
    track_id: Option<i64>,
}

#[derive(Debug, Deserialize)]
struct CocoCategory {
    id: i64,
    name: String,
}

/// The boxes of a COCO file, and how many annotations were skipped because their category name makes no class name.
#[derive(Debug, Clone, PartialEq)]
pub struct CocoBoxes {
    /// The boxes, in annotation order, with frame indices into the image folder.
    pub boxes: Vec<ImportedBox>,
    /// Annotations whose category name makes no class name ([`class_of_category`]), by category name.
    pub skipped: Vec<(String, usize)>,
}

/// The class of a category name: KITTI's classes case-insensitively (`person` and `bicycle` are COCO's names),
/// any other name as an open-set class ([`ObjectClass::Other`]) with its first letter upper-cased and runs of
/// other characters than letters, digits and `-` made one `_` (`traffic light` → `Traffic_light`); `None` for a
/// name that starts with no letter.
pub fn class_of_category(name: &str) -> Option<ObjectClass> {
    let lower = name.trim().to_ascii_lowercase();
    let kitti = match lower.as_str() {
        "person" | "pedestrian" => Some(ObjectClass::Pedestrian),
        "bicycle" | "cyclist" => Some(ObjectClass::Cyclist),
        "person_sitting" => Some(ObjectClass::PersonSitting),
        "dontcare" => Some(ObjectClass::DontCare),
        _ => ObjectClass::ALL
            .iter()
            .find(|c| c.as_str().eq_ignore_ascii_case(&lower))
            .cloned(),
    };
    kitti.or_else(|| {
        let words: Vec<&str> = name
            .trim()
            .split(|c: char| !(c.is_ascii_alphanumeric() || c == '-'))
            .filter(|w| !w.is_empty())
            .collect();
        let joined = words.join("_");
        let mut chars = joined.chars();
        let first = chars.next()?.to_ascii_uppercase();
        ObjectClass::parse(&format!("{first}{}", chars.as_str()))
    })
}

/// Reads a COCO file; `frames` are the file names of the image folder in frame order.
///
/// # Errors
/// [`DatasetError::Io`] when the file cannot be read; [`DatasetError::Parse`] naming the line for malformed
/// JSON or a missing field, an annotation whose `image_id` or `category_id` is unknown or whose `bbox` is not
/// four finite numbers with width and height ≥ 0, or an image whose `file_name` is not in the folder.
pub fn read_coco(path: &Path, frames: &[String]) -> Result<CocoBoxes, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::io(path, e))?;
    parse_coco(&text, path, frames)
}

/// Parses the text of a COCO file; `path` only labels errors.
///
/// # Errors
/// As [`read_coco`], without the I/O case.
pub fn parse_coco(text: &str, path: &Path, frames: &[String]) -> Result<CocoBoxes, DatasetError> {
    let file: CocoFile = serde_json::from_str(text)
        .map_err(|e| DatasetError::parse(path, e.line(), "json", format!("{e}").replace('\n', " ")))?;
    let locator = Locator::new(text);
    let frame_of: HashMap<&str, u32> = frames
        .iter()
        .enumerate()
        .map(|(i, name)| (name.as_str(), i as u32))
        .collect();
    let mut image_frame: HashMap<i64, u32> = HashMap::new();
    for image in &file.images {
        // COCO file names may carry a folder (`train/000001.jpg`); the folder's own names have none.
        let name = Path::new(&image.file_name)
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or(&image.file_name);
        let Some(&frame) = frame_of.get(name) else {
            return Err(DatasetError::parse(
                path,
                locator.line_of_id("images", image.id),
                "file_name",
                format!(
                    "image {} ({:?}) is not in the image folder ({} frames)",
                    image.id,
                    image.file_name,
                    frames.len()
                ),
            ));
        };
        if image_frame.insert(image.id, frame).is_some() {
            return Err(DatasetError::parse(
                path,
                locator.line_of_id("images", image.id),
                "id",
                format!("image id {} is given twice", image.id),
            ));
        }
    }
    let categories: HashMap<i64, &str> = file.categories.iter().map(|c| (c.id, c.name.as_str())).collect();
    let mut boxes = Vec::new();
    let mut skipped: Vec<(String, usize)> = Vec::new();
    for (k, a) in file.annotations.iter().enumerate() {
        let line = match a.id {
            Some(id) => locator.line_of_id("annotations", id),
            None => locator.line_of_section("annotations"),
        };
        let what = match a.id {
            Some(id) => format!("annotation {id}"),
            None => format!("annotation #{k}"),
        };
        let Some(&frame) = image_frame.get(&a.image_id) else {
            return Err(DatasetError::parse(
                path,
                line,
                "image_id",
                format!("{what}: image_id {} is not in `images`", a.image_id),
            ));
        };
        let class = match a.category_id {
            None => None,
            Some(c) => match categories.get(&c) {
                None => {
                    return Err(DatasetError::parse(
                        path,
                        line,
                        "category_id",
                        format!("{what}: category_id {c} is not in `categories`"),
                    ));
                }
                Some(name) => match class_of_category(name) {
                    Some(class) => Some(class),
                    None => {
                        match skipped.iter_mut().find(|(n, _)| n == name) {
                            Some((_, count)) => *count += 1,
                            None => skipped.push(((*name).to_owned(), 1)),
                        }
                        continue;
                    }
                },
            },
        };
        let [left, top, width, height] = a.bbox[..] else {
            return Err(DatasetError::parse(
                path,
                line,
                "bbox",
                format!(
                    "{what}: bbox has {} numbers, expected [left, top, width, height]",
                    a.bbox.len()
                ),
            ));
        };
        if !(width >= 0.0 && height >= 0.0 && left.is_finite() && top.is_finite()) {
            return Err(DatasetError::parse(
                path,
                line,
                "bbox",
                format!(
                    "{what}: bbox {:?} needs finite numbers and a width and height ≥ 0",
                    a.bbox
                ),
            ));
        }
        boxes.push(ImportedBox {
            frame,
            track_id: a.track_id.filter(|t| *t >= 0).unwrap_or(-1),
            bbox: Box2d::new(left, top, left + width, top + height),
            class,
            line,
        });
    }
    Ok(CocoBoxes { boxes, skipped })
}

/// Finds the line of an entry of a JSON array from its text: the first `"id": ID` after the array's key.
struct Locator<'a> {
    text: &'a str,
}

impl<'a> Locator<'a> {
    fn new(text: &'a str) -> Self {
        Self { text }
    }

    fn line_at(&self, offset: usize) -> usize {
        self.text[..offset.min(self.text.len())].matches('\n').count() + 1
    }

    /// The line of the key `"section"`, or 1.
    fn line_of_section(&self, section: &str) -> usize {
        self.text
            .find(&format!("\"{section}\""))
            .map_or(1, |o| self.line_at(o))
    }

    /// The line of the first `"id": id` after the key `"section"`, or the section's line.
    fn line_of_id(&self, section: &str, id: i64) -> usize {
        let Some(start) = self.text.find(&format!("\"{section}\"")) else {
            return 1;
        };
        let rest = &self.text[start..];
        let mut offset = 0;
        while let Some(found) = rest[offset..].find("\"id\"") {
            let at = offset + found + 4;
            let value = rest[at..].trim_start().strip_prefix(':').map(str::trim_start);
            if let Some(value) = value {
                let digits: String = value
                    .chars()
                    .take_while(|c| c.is_ascii_digit() || *c == '-')
                    .collect();
                if digits.parse::<i64>().ok() == Some(id) {
                    return self.line_at(start + offset + found);
                }
            }
            offset = at;
        }
        self.line_at(start)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const COCO: &str = r#"{
  "images": [
    {"id": 7, "file_name": "b.jpg", "width": 32, "height": 20},
    {"id": 3, "file_name": "seq/a.jpg", "width": 32, "height": 20}
  ],
  "annotations": [
    {"id": 1, "image_id": 3, "category_id": 1, "bbox": [1, 2, 10, 5], "track_id": 4},
    {"id": 2, "image_id": 7, "category_id": 2, "bbox": [3, 3, 4, 4]},
    {"id": 5, "image_id": 7, "category_id": 9, "bbox": [3, 3, 4, 4]}
  ],
  "categories": [{"id": 1, "name": "car"}, {"id": 2, "name": "person"}, {"id": 9, "name": "dog"}]
}"#;

    fn frames() -> Vec<String> {
        vec!["a.jpg".to_owned(), "b.jpg".to_owned()]
    }

    #[test]
    fn coco_annotations_become_boxes_on_their_frames_with_kitti_classes() {
        let out = parse_coco(COCO, Path::new("c.json"), &frames()).unwrap();
        assert_eq!(out.boxes.len(), 3);
        let a = &out.boxes[0];
        assert_eq!(
            (a.frame, a.track_id, a.class.clone(), a.line),
            (0, 4, Some(ObjectClass::Car), 7)
        );
        assert_eq!(a.bbox, Box2d::new(1.0, 2.0, 11.0, 7.0));
        let b = &out.boxes[1];
        assert_eq!(
            (b.frame, b.track_id, b.class.clone()),
            (1, -1, Some(ObjectClass::Pedestrian))
        );
        // A category outside KITTI's classes is an open-set class.
        assert_eq!(out.boxes[2].class, Some(ObjectClass::Other("Dog".into())));
        assert!(out.skipped.is_empty(), "{:?}", out.skipped);
    }

    #[test]
    fn bad_coco_files_are_named_with_file_and_line() {
        let cases = [
            (
                COCO.replace(
                    "\"image_id\": 7, \"category_id\": 2",
                    "\"image_id\": 8, \"category_id\": 2",
                ),
                "c.json:8: field `image_id`",
            ),
            (
                COCO.replace("[3, 3, 4, 4]},", "[3, 3, 4]},"),
                "c.json:8: field `bbox`",
            ),
            (
                COCO.replace("[1, 2, 10, 5]", "[1, 2, -10, 5]"),
                "c.json:7: field `bbox`",
            ),
            (
                COCO.replace("\"category_id\": 9", "\"category_id\": 10"),
                "c.json:9: field `category_id`",
            ),
            (COCO.replace("b.jpg", "z.jpg"), "c.json:3: field `file_name`"),
            (
                COCO.replace("\"bbox\": [1, 2, 10, 5],", "\"bbox\": [1, 2, 10, 5]"),
                "c.json:7: field `json`",
            ),
            (COCO.replace("\"image_id\": 3,", ""), "c.json:7: field `json`"),
        ];
        for (text, expected) in cases {
            let err = parse_coco(&text, Path::new("c.json"), &frames())
                .unwrap_err()
                .to_string();
            assert!(err.starts_with(expected), "expected {expected}: {err}");
            assert!(!err.contains('\n'), "{err}");
        }
    }

    #[test]
    fn category_names_map_to_kitti_classes() {
        assert_eq!(class_of_category("Car"), Some(ObjectClass::Car));
        assert_eq!(class_of_category("truck"), Some(ObjectClass::Truck));
        assert_eq!(class_of_category("bicycle"), Some(ObjectClass::Cyclist));
        assert_eq!(
            class_of_category(" traffic light "),
            Some(ObjectClass::Other("Traffic_light".into()))
        );
        assert_eq!(
            class_of_category("e-scooter"),
            Some(ObjectClass::Other("E-scooter".into()))
        );
        assert_eq!(class_of_category("3d thing"), None);
        assert_eq!(class_of_category("  "), None);
    }
}
