//! Guarantees of the output files: `.vti` files read back with the exact
//! grid geometry, array names, component counts and values (f32-rounded
//! for F32, bit-exact for F64), and their appended block, decoded here
//! independently of the reader, holds each array as VTK lays out cell data
//! (a UInt64 byte count, then little-endian values, x fastest, components
//! interleaved); non-finite data is refused with an error
//! naming the array and without touching an existing file; PNG frames are
//! upscaled and oriented with the domain's top row at the image's top;
//! a run's frames carry the colour bar and the step stamp, and `rockflow
//! animate` turns them into GIFs (bad input: exit 2 naming the argument);
//! atomic writes replace old content completely.

use std::path::Path;

use rockflow::output::atomic::{write_atomic, write_json_atomic};
use rockflow::output::png::{write_scalar_png, write_yielded_png};
use rockflow::output::vti::{read_vti, write_vti};
use rockflow::output::{FieldArray, Fields, OutputError, Precision};

const NX: usize = 7;
const NY: usize = 5;

/// A scalar and a 3-component array with values that are not exactly
/// representable in f32, so rounding is actually exercised.
fn sample(precision: Precision) -> Fields {
    let cells = NX * NY;
    let rho = (0..cells).map(|i| 1.0 + 0.1 * i as f64 / 3.0).collect();
    let vel = (0..cells * 3)
        .map(|i| (i as f64 * 0.37).sin() * 1e-3 - 2.5e-7)
        .collect();
    Fields {
        nx: NX,
        ny: NY,
        spacing: 0.1 / 3.0,
        origin: [-0.25, 1.0 / 7.0],
        precision,
        arrays: vec![
            FieldArray {
                name: "density".into(),
                components: 1,
                data: rho,
            },
            FieldArray {
                name: "velocity".into(),
                components: 3,
                data: vel,
            },
        ],
    }
}

fn round_trip(precision: Precision) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nested/dir/fields.vti");
    let fields = sample(precision);
    write_vti(&path, &fields).unwrap();
    let back = read_vti(&path).unwrap();

    assert_eq!((back.nx, back.ny), (NX, NY));
    assert_eq!(back.spacing.to_bits(), fields.spacing.to_bits());
    assert_eq!(
        back.origin.map(f64::to_bits),
        fields.origin.map(f64::to_bits)
    );
    assert_eq!(back.precision, precision);
    assert_eq!(back.arrays.len(), fields.arrays.len());
    for (a, b) in fields.arrays.iter().zip(&back.arrays) {
        assert_eq!(a.name, b.name);
        assert_eq!(a.components, b.components);
        let expected: Vec<f64> = match precision {
            Precision::F32 => a.data.iter().map(|&v| f64::from(v as f32)).collect(),
            Precision::F64 => a.data.clone(),
        };
        assert_eq!(b.data, expected, "array {}", a.name);
    }
    assert_eq!(back.array("velocity").unwrap().components, 3);
    assert!(back.array("missing").is_none());
}

#[test]
fn vti_round_trips_float32() {
    round_trip(Precision::F32);
}

#[test]
fn vti_round_trips_float64() {
    round_trip(Precision::F64);
}

#[test]
fn vti_header_is_what_paraview_expects() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.vti");
    write_vti(&path, &sample(Precision::F32)).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let text = String::from_utf8_lossy(&bytes);
    for needle in [
        r#"<VTKFile type="ImageData" version="1.0" byte_order="LittleEndian" header_type="UInt64">"#,
        r#"WholeExtent="0 7 0 5 0 1""#,
        r#"<DataArray type="Float32" Name="density" NumberOfComponents="1" format="appended" offset="0"/>"#,
        // 8-byte count + 35 cells * 4 bytes.
        r#"Name="velocity" NumberOfComponents="3" format="appended" offset="148"/>"#,
        r#"<AppendedData encoding="raw">"#,
    ] {
        assert!(text.contains(needle), "missing {needle}");
    }
    assert!(bytes.ends_with(b"</AppendedData>\n</VTKFile>\n"));
}

/// The appended block decoded by hand (not by `read_vti`): for each array in file order, a
/// little-endian UInt64 byte count and then the values, cell x + nx·y with components
/// interleaved, which is VTK's cell-data order (x fastest). Origin and spacing are written
/// so that they parse back to the same f64.
#[test]
fn vti_appended_data_is_vtk_cell_order() {
    for precision in [Precision::F32, Precision::F64] {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.vti");
        let fields = sample(precision);
        write_vti(&path, &fields).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let text = String::from_utf8_lossy(&bytes);
        let (s, [ox, oy]) = (fields.spacing, fields.origin);
        assert!(
            text.contains(&format!(
                r#"Origin="{ox:?} {oy:?} 0" Spacing="{s:?} {s:?} {s:?}""#
            )),
            "origin and spacing"
        );
        let open = b"<AppendedData encoding=\"raw\">";
        let at = bytes
            .windows(open.len())
            .position(|w| w == open)
            .expect("appended data");
        let underscore = at + bytes[at..].iter().position(|&b| b == b'_').unwrap();
        let mut pos = underscore + 1;
        let size = match precision {
            Precision::F32 => 4,
            Precision::F64 => 8,
        };
        for a in &fields.arrays {
            let count = u64::from_le_bytes(bytes[pos..pos + 8].try_into().unwrap()) as usize;
            pos += 8;
            assert_eq!(count, NX * NY * a.components * size, "array {}", a.name);
            for y in 0..NY {
                for x in 0..NX {
                    for c in 0..a.components {
                        let k = (x + NX * y) * a.components + c;
                        let raw = &bytes[pos + k * size..pos + (k + 1) * size];
                        let (got, want) = match precision {
                            Precision::F32 => (
                                f64::from(f32::from_le_bytes(raw.try_into().unwrap())),
                                f64::from(a.data[k] as f32),
                            ),
                            Precision::F64 => {
                                (f64::from_le_bytes(raw.try_into().unwrap()), a.data[k])
                            }
                        };
                        assert_eq!(
                            got.to_bits(),
                            want.to_bits(),
                            "{} cell ({x}, {y}) component {c}",
                            a.name
                        );
                    }
                }
            }
            pos += count;
        }
        assert_eq!(&bytes[pos..], b"\n  </AppendedData>\n</VTKFile>\n");
    }
}

fn dir_entries(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect()
}

#[test]
fn vti_refuses_non_finite_and_keeps_old_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fields.vti");
    write_vti(&path, &sample(Precision::F64)).unwrap();
    let before = std::fs::read(&path).unwrap();

    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut fields = sample(Precision::F64);
        fields.arrays[1].data[10] = bad;
        let err = write_vti(&path, &fields).unwrap_err();
        assert!(matches!(err, OutputError::Format { .. }), "{err}");
        let msg = err.to_string();
        assert!(msg.contains("velocity"), "{msg}");
        assert!(msg.contains("fields.vti"), "{msg}");
    }
    // Finite in f64 but infinite once stored as f32.
    let mut fields = sample(Precision::F32);
    fields.arrays[0].data[0] = 1e300;
    let msg = write_vti(&path, &fields).unwrap_err().to_string();
    assert!(msg.contains("density"), "{msg}");

    assert_eq!(std::fs::read(&path).unwrap(), before);
    assert_eq!(dir_entries(dir.path()), ["fields.vti"]);
}

#[test]
fn vti_rejects_wrong_array_length() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fields.vti");
    let mut fields = sample(Precision::F32);
    fields.arrays[1].data.pop();
    let msg = write_vti(&path, &fields).unwrap_err().to_string();
    assert!(msg.contains("velocity"), "{msg}");
    assert!(!path.exists());
}

fn viridis(t: f64) -> image::Rgb<u8> {
    let c = colorous::VIRIDIS.eval_continuous(t);
    image::Rgb([c.r, c.g, c.b])
}

#[test]
fn scalar_png_is_upscaled_and_top_row_is_domain_top() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("frames/rho.png");
    let mut values = vec![0.5; NX * NY];
    values[(NY - 1) * NX] = 1.0; // cell (0, ny-1): top-left in the image
    values[0] = -3.0; // cell (0, 0): clamped to the low end
    values[NX - 1] = f64::NAN; // cell (nx-1, 0)
    let mut solid = vec![false; NX * NY];
    solid[NX * NY - 1] = true; // cell (nx-1, ny-1)
    write_scalar_png(&path, NX, NY, &values, Some(&solid), (0.0, 1.0)).unwrap();

    let img = image::open(&path).unwrap().to_rgb8();
    let f = 480u32.div_ceil(NX as u32); // 69
    assert_eq!(img.dimensions(), (NX as u32 * f, NY as u32 * f));
    let (w, h) = img.dimensions();
    assert_eq!(*img.get_pixel(0, 0), viridis(1.0));
    assert_eq!(*img.get_pixel(f - 1, f - 1), viridis(1.0));
    assert_eq!(*img.get_pixel(f, 0), viridis(0.5));
    assert_eq!(*img.get_pixel(0, h - 1), viridis(0.0));
    assert_eq!(*img.get_pixel(w - 1, h - 1), image::Rgb([255, 0, 255]));
    assert_eq!(*img.get_pixel(w - 1, 0), image::Rgb([128, 128, 128]));
}

#[test]
fn yielded_png_colours_and_orientation() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("yield.png");
    let mut yielded = vec![false; NX * NY];
    yielded[(NY - 1) * NX] = true;
    let mut solid = vec![false; NX * NY];
    solid[0] = true;
    write_yielded_png(&path, NX, NY, &yielded, Some(&solid)).unwrap();

    let img = image::open(&path).unwrap().to_rgb8();
    let (w, h) = img.dimensions();
    assert_eq!(*img.get_pixel(0, 0), image::Rgb([255, 255, 255]));
    assert_eq!(*img.get_pixel(w - 1, 0), image::Rgb([40, 90, 200]));
    assert_eq!(*img.get_pixel(0, h - 1), image::Rgb([128, 128, 128]));
}

#[test]
fn large_grid_png_is_not_upscaled() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("big.png");
    let (nx, ny) = (1000, 3);
    write_scalar_png(&path, nx, ny, &vec![0.0; nx * ny], None, (0.0, 1.0)).unwrap();
    assert_eq!(
        image::open(&path).unwrap().to_rgb8().dimensions(),
        (1000, 3)
    );
}

#[test]
fn long_grid_png_is_shrunk_to_the_frame_side() {
    // 3300 cells long: k = ⌈3300/1600⌉ = 3, so 1100 × 2 pixels; a pixel is the mean colour
    // of its 3 × 3 cells: grey over the solid half, viridis(0) over the fluid, and the block
    // straddling x = 1650 (1650 = 3 · 550: the block starting there is all fluid) fluid.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("long.png");
    let (nx, ny) = (3300, 6);
    let solid: Vec<bool> = (0..nx * ny).map(|i| i % nx < 1650).collect();
    write_scalar_png(&path, nx, ny, &vec![0.0; nx * ny], Some(&solid), (0.0, 1.0)).unwrap();
    let img = image::open(&path).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (1100, 2));
    assert_eq!(*img.get_pixel(0, 0), image::Rgb([128, 128, 128]));
    let v = colorous::VIRIDIS.eval_continuous(0.0);
    assert_eq!(*img.get_pixel(1099, 1), image::Rgb([v.r, v.g, v.b]));
    assert_eq!(*img.get_pixel(550, 0), image::Rgb([v.r, v.g, v.b]));
}

#[test]
fn png_rejects_wrong_lengths() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.png");
    assert!(write_scalar_png(&path, NX, NY, &[0.0; 3], None, (0.0, 1.0)).is_err());
    let solid = [false; 3];
    assert!(write_yielded_png(&path, NX, NY, &[false; NX * NY], Some(&solid)).is_err());
    assert!(!path.exists());
}

#[test]
fn write_atomic_replaces_existing_content() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a/b/file.txt");
    write_atomic(&path, b"a much longer first version of the file").unwrap();
    write_atomic(&path, b"short").unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), b"short");
    assert_eq!(dir_entries(path.parent().unwrap()), ["file.txt"]);
}

#[test]
fn write_json_atomic_is_pretty_with_trailing_newline() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("meta.json");
    write_json_atomic(&path, &serde_json::json!({"step": 3})).unwrap();
    assert_eq!(
        std::fs::read_to_string(&path).unwrap(),
        "{\n  \"step\": 3\n}\n"
    );
}

/// A tiny SI Bingham channel (8 × 10 cells, dx = 1 mm, dt = 0.1 ms), frames at steps 0, 10
/// and 20: milliseconds to run.
const TINY_SI: &str = "[domain]\nnx = 8\nny = 10\nunits = \"si\"\ndx = 1e-3\ndt = 1e-4\n\
[boundary]\nx = \"periodic\"\ny = \"wall\"\n[fluid]\nviscosity = 1e-4\ndensity = 1000.0\n\
body_force = [1e-1, 0.0]\nyield_stress = 1e-4\n[run]\nsteps = 20\nbackend = \"cpu\"\n\
check_every = 10\nframes_every = 10\nfields_every = 20\n";

fn rockflow(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_rockflow"))
        .args(args)
        .output()
        .expect("the rockflow binary runs")
}

/// Runs TINY_SI into `dir/out` and returns that folder.
fn tiny_run(dir: &Path) -> std::path::PathBuf {
    let case = dir.join("tiny.toml");
    std::fs::write(&case, TINY_SI).unwrap();
    let out = dir.join("out");
    let o = rockflow(&[
        "run",
        case.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

/// Whether any pixel of rows [y0, y1) is ink (dark on the light panel).
fn has_ink(img: &image::RgbImage, y0: u32, y1: u32) -> bool {
    (y0..y1).any(|y| (0..img.width()).any(|x| img.get_pixel(x, y).0.iter().all(|&c| c < 90)))
}

#[test]
fn run_frames_are_enlarged_with_a_colour_bar_and_a_step_stamp() {
    use rockflow::output::png::{BAR_HEIGHT, BAR_MARGIN, BAR_TOP, LEGEND_HEIGHT, STAMP_HEIGHT};
    let dir = tempfile::tempdir().unwrap();
    let out = tiny_run(dir.path());
    let frame = |step: u32| {
        let p = out.join(format!("frames/velocity_{step:08}.png"));
        image::open(&p).unwrap().to_rgb8()
    };
    let (a, b) = (frame(10), frame(20));
    // 10 cells on the long side → ⌈480 / 10⌉ = 48 px per cell; the panel below the field.
    let (f, field_h) = (48u32, 10 * 48u32);
    assert_eq!(a.dimensions(), (8 * f, field_h + LEGEND_HEIGHT as u32));
    // The bar: each column is viridis at its fraction of the bar, 0 at the first, 1 at the
    // last (the range is [0, max |u|]).
    let (x0, x1) = (BAR_MARGIN as u32, a.width() - BAR_MARGIN as u32);
    let y = field_h + (BAR_TOP + BAR_HEIGHT / 2) as u32;
    assert_eq!(*a.get_pixel(x0, y), viridis(0.0));
    assert_eq!(*a.get_pixel(x1 - 1, y), viridis(1.0));
    for x in x0..x1 {
        let t = (x - x0) as f64 / (x1 - 1 - x0) as f64;
        assert_eq!(*a.get_pixel(x, y), viridis(t), "bar column {x}");
    }
    // The bar is not the field: the field's row at the same height from its top is one
    // colour across (a channel flow varies in y only), the bar's row is not.
    let field_row = field_h / 2;
    assert!((0..a.width()).all(|x| a.get_pixel(x, field_row) == a.get_pixel(0, field_row)));
    assert_ne!(a.get_pixel(x0, y), a.get_pixel(x1 - 1, y));
    // Labels under the bar and a stamp above it are drawn, and the stamp changes with the step.
    let (bar_bottom, panel_bottom) = (y + BAR_HEIGHT as u32, a.height());
    assert!(
        has_ink(&a, bar_bottom, panel_bottom),
        "no labels under the bar"
    );
    let stamp = |img: &image::RgbImage| {
        let rows = field_h + 1..field_h + STAMP_HEIGHT as u32;
        assert!(has_ink(img, rows.start, rows.end), "no stamp");
        rows.flat_map(|y| (0..img.width()).map(move |x| img.get_pixel(x, y).0))
            .collect::<Vec<_>>()
    };
    assert_ne!(
        stamp(&a),
        stamp(&b),
        "the stamp of step 10 and step 20 is the same"
    );
    // The yield map gets the panel too (swatches instead of a bar).
    let yielded = image::open(out.join("frames/yielded_00000010.png")).unwrap();
    assert_eq!(yielded.to_rgb8().dimensions(), a.dimensions());
}

#[test]
fn animate_turns_each_quantitys_frames_into_a_gif() {
    use image::AnimationDecoder;
    let dir = tempfile::tempdir().unwrap();
    let out = tiny_run(dir.path());
    let o = rockflow(&["animate", out.to_str().unwrap(), "--fps", "5"]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let png_size = image::open(out.join("frames/velocity_00000000.png"))
        .unwrap()
        .to_rgb8()
        .dimensions();
    for quantity in ["velocity", "yielded"] {
        let file = std::fs::File::open(out.join(format!("{quantity}.gif"))).unwrap();
        let decoder = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(file)).unwrap();
        let frames = decoder.into_frames().collect_frames().unwrap();
        assert_eq!(frames.len(), 3, "{quantity}: steps 0, 10, 20");
        for fr in &frames {
            assert_eq!(fr.buffer().dimensions(), png_size);
            // 5 fps: 200 ms a frame.
            assert_eq!(fr.delay().numer_denom_ms(), (200, 1));
        }
    }
    // One quantity into a named file.
    let gif = dir.path().join("u.gif");
    let o = rockflow(&[
        "animate",
        out.to_str().unwrap(),
        "--quantity",
        "velocity",
        "--output",
        gif.to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(image::open(&gif).unwrap().to_rgb8().dimensions(), png_size);
}

#[test]
fn animate_refuses_bad_input_naming_the_argument() {
    let dir = tempfile::tempdir().unwrap();
    let out = tiny_run(dir.path());
    let out_s = out.to_str().unwrap();
    let bad = |args: &[&str], fragments: &[&str]| {
        let o = rockflow(args);
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        for f in fragments {
            assert!(err.contains(f), "{args:?}: `{f}` not in {err}");
        }
        assert!(!err.contains("panicked"), "{err}");
    };
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    bad(
        &["animate", empty.to_str().unwrap()],
        &["OUT_DIR", "no frames"],
    );
    bad(&["animate", out_s, "--fps", "0"], &["--fps 0", "[1, 50]"]);
    bad(&["animate", out_s, "--fps", "51"], &["--fps 51", "[1, 50]"]);
    bad(
        &["animate", out_s, "--quantity", "pressure"],
        &["--quantity pressure", "velocity, yielded"],
    );
    bad(
        &["animate", out_s, "--output", "x.gif"],
        &["--output", "--quantity"],
    );
    // A frame of another size (a 3 × 2 PNG written under a frame's name).
    let odd = out.join("frames/velocity_00000030.png");
    write_scalar_png(&odd, 3, 2, &[0.0; 6], None, (0.0, 1.0)).unwrap();
    bad(
        &["animate", out_s],
        &["velocity_00000030.png", "must be one size"],
    );
    assert!(!out.join("velocity.gif").exists(), "no GIF after a refusal");
}
