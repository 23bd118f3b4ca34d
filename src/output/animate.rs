//! `rockflow animate`: a run's frames (`frames/<quantity>_<step>.png`) as animated GIFs, one
//! per quantity, frames in step order.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use image::codecs::gif::{GifEncoder, Repeat};
use image::{Delay, Frame};

use super::atomic::write_atomic;
use super::OutputError;

/// Frame rates a GIF can hold: its delays are whole centiseconds, and viewers slow delays
/// under 2 cs (above 50 fps) down to 10 cs.
pub const FPS_RANGE: std::ops::RangeInclusive<u32> = 1..=50;

/// What `animate` can refuse or fail at.
#[derive(Debug, thiserror::Error)]
pub enum AnimateError {
    #[error("--fps {fps}: allowed a whole number in [{}, {}]", FPS_RANGE.start(), FPS_RANGE.end())]
    Fps { fps: u32 },
    #[error("OUT_DIR {}: no frames (expected frames/<quantity>_<step>.png, written by `rockflow run` with [run] frames_every)", .dir.display())]
    NoFrames { dir: PathBuf },
    #[error("--quantity {quantity}: no such frames in {}; allowed: {}", .dir.display(), .found.join(", "))]
    UnknownQuantity {
        quantity: String,
        dir: PathBuf,
        found: Vec<String>,
    },
    #[error("--output: one file but frames of {} quantities ({}); pick one with --quantity", .found.len(), .found.join(", "))]
    OutputNeedsOneQuantity { found: Vec<String> },
    #[error("frame {}: {width}x{height} pixels, but the first {quantity} frame is {first_width}x{first_height}; all frames of an animation must be one size", .file.display())]
    SizeMismatch {
        file: PathBuf,
        quantity: String,
        width: u32,
        height: u32,
        first_width: u32,
        first_height: u32,
    },
    #[error("frame {}: not a readable PNG ({message})", .file.display())]
    Unreadable { file: PathBuf, message: String },
    #[error(transparent)]
    Output(#[from] OutputError),
}

impl AnimateError {
    /// Whether the input was at fault (exit 2) rather than the encoding or the disc (exit 1).
    pub fn is_bad_input(&self) -> bool {
        !matches!(self, Self::Output(_))
    }
}

/// What to animate.
#[derive(Clone, Debug)]
pub struct AnimateOptions {
    /// Frames per second.
    pub fps: u32,
    /// Only this quantity (e.g. "velocity"); none: every quantity found.
    pub quantity: Option<String>,
    /// The GIF to write (one quantity only); none: OUT_DIR/<quantity>.gif.
    pub output: Option<PathBuf>,
}

/// The frame files under `out_dir/frames`, by quantity, each in step order. A name that is
/// not `<quantity>_<digits>.png` (a temporary file, a copy) is not a frame.
pub fn find_frames(out_dir: &Path) -> BTreeMap<String, Vec<PathBuf>> {
    let mut by_quantity: BTreeMap<String, Vec<(u64, PathBuf)>> = BTreeMap::new();
    let entries = std::fs::read_dir(out_dir.join("frames"))
        .into_iter()
        .flatten();
    for entry in entries.flatten() {
        let path = entry.path();
        let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
            continue;
        };
        let Some((quantity, step)) = name
            .strip_suffix(".png")
            .and_then(|stem| stem.rsplit_once('_'))
        else {
            continue;
        };
        if quantity.is_empty() || step.is_empty() || !step.bytes().all(|b| b.is_ascii_digit()) {
            continue;
        }
        if let Ok(step) = step.parse::<u64>() {
            let frames = by_quantity.entry(quantity.to_string()).or_default();
            frames.push((step, path));
        }
    }
    by_quantity
        .into_iter()
        .map(|(q, mut frames)| {
            frames.sort();
            (q, frames.into_iter().map(|(_, p)| p).collect())
        })
        .collect()
}

/// Writes the animations and returns their paths.
pub fn animate(out_dir: &Path, options: &AnimateOptions) -> Result<Vec<PathBuf>, AnimateError> {
    if !FPS_RANGE.contains(&options.fps) {
        return Err(AnimateError::Fps { fps: options.fps });
    }
    let mut frames = find_frames(out_dir);
    if frames.is_empty() {
        return Err(AnimateError::NoFrames {
            dir: out_dir.to_path_buf(),
        });
    }
    if let Some(q) = &options.quantity {
        let found: Vec<String> = frames.keys().cloned().collect();
        match frames.remove_entry(q) {
            Some(one) => frames = BTreeMap::from([one]),
            None => {
                return Err(AnimateError::UnknownQuantity {
                    quantity: q.clone(),
                    dir: out_dir.to_path_buf(),
                    found,
                })
            }
        }
    }
    if options.output.is_some() && frames.len() > 1 {
        let found = frames.keys().cloned().collect();
        return Err(AnimateError::OutputNeedsOneQuantity { found });
    }
    let mut written = Vec::new();
    for (quantity, files) in &frames {
        let path = match &options.output {
            Some(p) => p.clone(),
            None => out_dir.join(format!("{quantity}.gif")),
        };
        let gif = encode_gif(quantity, files, options.fps, &path)?;
        write_atomic(&path, &gif)?;
        written.push(path);
    }
    Ok(written)
}

/// One quantity's frames as a looping GIF, each shown 1/fps s; every frame must be the
/// first one's size.
fn encode_gif(
    quantity: &str,
    files: &[PathBuf],
    fps: u32,
    path: &Path,
) -> Result<Vec<u8>, AnimateError> {
    let mut gif = Vec::new();
    let encode_err = |e: image::ImageError| {
        AnimateError::Output(OutputError::format(
            path,
            format!("GIF encoding failed: {e}"),
        ))
    };
    {
        // Speed 10 of 1–30 (NeuQuant sampling): near the best palette at a tenth of its time.
        let mut encoder = GifEncoder::new_with_speed(&mut gif, 10);
        encoder.set_repeat(Repeat::Infinite).map_err(encode_err)?;
        let delay = Delay::from_numer_denom_ms(1000, fps);
        let mut first_size = None;
        for file in files {
            let img = image::open(file)
                .map_err(|e| AnimateError::Unreadable {
                    file: file.clone(),
                    message: e.to_string(),
                })?
                .to_rgba8();
            let (width, height) = img.dimensions();
            let (first_width, first_height) = *first_size.get_or_insert((width, height));
            if (width, height) != (first_width, first_height) {
                return Err(AnimateError::SizeMismatch {
                    file: file.clone(),
                    quantity: quantity.to_string(),
                    width,
                    height,
                    first_width,
                    first_height,
                });
            }
            encoder
                .encode_frame(Frame::from_parts(img, 0, 0, delay))
                .map_err(encode_err)?;
        }
    }
    Ok(gif)
}
