//! The `[[obstacles]]` of a case in lattice cells (`sdf::Shape`), ready to be rasterised once
//! into the solid cells, the solid fractions and the distance field (src/scene/sdf.rs).

use super::image_mask::{self, ImageMask};
use super::polygon::Polygon;
use super::sdf::Shape;
use crate::case::{CaseError, Obstacle};
use crate::units::Units;
use std::path::Path;

/// The obstacles as lattice shapes. Polygons and images are checked here as in validation, so
/// a shape that cannot be built names its key (`obstacles[k].points`, `obstacles[k].file`).
pub fn shapes(obstacles: &[Obstacle], units: &Units, file: &Path) -> Result<Vec<Shape>, CaseError> {
    let len = |v: f64| units.length(v);
    obstacles
        .iter()
        .enumerate()
        .map(|(k, ob)| {
            let invalid = |field: &str, value: String, reason: String| CaseError::Invalid {
                file: file.to_path_buf(),
                field: format!("obstacles[{k}].{field}"),
                value,
                reason,
            };
            Ok(match ob {
                Obstacle::Circle { x, y, radius } => Shape::Circle {
                    centre: [len(*x), len(*y)],
                    radius: len(*radius),
                },
                Obstacle::Rectangle { x0, y0, x1, y1 } => Shape::Rectangle {
                    lo: [len(*x0), len(*y0)],
                    hi: [len(*x1), len(*y1)],
                },
                Obstacle::Polygon { points } => {
                    let pts = points.iter().map(|p| [len(p[0]), len(p[1])]).collect();
                    Shape::Polygon(Polygon::new(pts).map_err(|e| {
                        invalid("points", format!("{} points", points.len()), e.to_string())
                    })?)
                }
                Obstacle::Image {
                    file: image,
                    x0,
                    y0,
                    pixel_size,
                    solid,
                    threshold,
                } => {
                    let path = image_mask::resolve(file, image);
                    Shape::Image(
                        ImageMask::load(
                            &path,
                            *solid,
                            *threshold,
                            [len(*x0), len(*y0)],
                            len(*pixel_size),
                        )
                        .map_err(|e| invalid("file", format!("{image:?}"), e))?,
                    )
                }
            })
        })
        .collect()
}
