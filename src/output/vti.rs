//! VTK XML ImageData (`.vti`) with raw appended binary data: compact,
//! exact, and opened directly by ParaView. The reader understands only
//! what the writer produces, which is all the tests and tools need.

use std::path::Path;

use super::atomic::write_atomic;
use super::{FieldArray, Fields, OutputError, Precision};

/// Writes `fields` as cell data on a one-cell-thick slab, atomically.
///
/// Refuses non-finite values (and, for F32, values that overflow f32) so
/// that a blown-up simulation never produces a plausible-looking file.
pub fn write_vti(path: &Path, fields: &Fields) -> Result<(), OutputError> {
    validate(fields).map_err(|m| OutputError::format(path, m))?;
    write_atomic(path, &encode(fields))
}

/// Reads a file written by [`write_vti`]. With no arrays the precision
/// cannot be known and is reported as F64.
pub fn read_vti(path: &Path) -> Result<Fields, OutputError> {
    let bytes = std::fs::read(path).map_err(|e| OutputError::io(path, e))?;
    parse(&bytes).map_err(|m| OutputError::format(path, m))
}

fn value_size(precision: Precision) -> usize {
    match precision {
        Precision::F32 => 4,
        Precision::F64 => 8,
    }
}

fn validate(f: &Fields) -> Result<(), String> {
    if f.nx == 0 || f.ny == 0 {
        return Err(format!("empty grid {}x{}", f.nx, f.ny));
    }
    if !(f.spacing.is_finite() && f.spacing > 0.0) {
        return Err(format!("spacing {} is not positive and finite", f.spacing));
    }
    if !f.origin.iter().all(|v| v.is_finite()) {
        return Err(format!("origin {:?} is not finite", f.origin));
    }
    for (k, a) in f.arrays.iter().enumerate() {
        validate_array(f, a)?;
        if f.arrays[..k].iter().any(|b| b.name == a.name) {
            return Err(format!("duplicate array name \"{}\"", a.name));
        }
    }
    Ok(())
}

fn validate_array(f: &Fields, a: &FieldArray) -> Result<(), String> {
    // Names go into an XML attribute unescaped, and the reader does not
    // unescape, so characters that would need escaping are refused.
    if a.name.is_empty() || a.name.contains(['"', '<', '>', '&']) {
        return Err(format!(
            "array name {:?} is empty or needs XML escaping",
            a.name
        ));
    }
    if a.components == 0 {
        return Err(format!("array \"{}\" has zero components", a.name));
    }
    let expected = (f.nx * f.ny).checked_mul(a.components);
    if Some(a.data.len()) != expected {
        return Err(format!(
            "array \"{}\" has {} values, expected {}x{}x{}",
            a.name,
            a.data.len(),
            f.nx,
            f.ny,
            a.components
        ));
    }
    let bad = |v: f64| match f.precision {
        Precision::F32 => !(v as f32).is_finite(),
        Precision::F64 => !v.is_finite(),
    };
    if let Some(i) = a.data.iter().position(|&v| bad(v)) {
        let cell = i / a.components;
        return Err(format!(
            "array \"{}\" has non-finite value {} at cell ({}, {}) component {} (precision {:?})",
            a.name,
            a.data[i],
            cell % f.nx,
            cell / f.nx,
            i % a.components,
            f.precision
        ));
    }
    Ok(())
}

fn encode(f: &Fields) -> Vec<u8> {
    let size = value_size(f.precision);
    let ty = match f.precision {
        Precision::F32 => "Float32",
        Precision::F64 => "Float64",
    };
    let extent = format!("0 {} 0 {} 0 1", f.nx, f.ny);
    // `{:?}` prints the shortest string that parses back to the same f64.
    let (s, [ox, oy]) = (f.spacing, f.origin);
    let mut xml = format!(
        "<?xml version=\"1.0\"?>\n\
         <VTKFile type=\"ImageData\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n  \
         <ImageData WholeExtent=\"{extent}\" Origin=\"{ox:?} {oy:?} 0\" Spacing=\"{s:?} {s:?} {s:?}\">\n    \
         <Piece Extent=\"{extent}\">\n      <CellData>\n"
    );
    let mut offset = 0usize;
    for a in &f.arrays {
        xml.push_str(&format!(
            "        <DataArray type=\"{ty}\" Name=\"{}\" NumberOfComponents=\"{}\" format=\"appended\" offset=\"{offset}\"/>\n",
            a.name, a.components
        ));
        offset += 8 + a.data.len() * size;
    }
    xml.push_str(
        "      </CellData>\n    </Piece>\n  </ImageData>\n  <AppendedData encoding=\"raw\">\n   _",
    );
    let tail = b"\n  </AppendedData>\n</VTKFile>\n";
    let mut out = Vec::with_capacity(xml.len() + offset + tail.len());
    out.extend_from_slice(xml.as_bytes());
    for a in &f.arrays {
        out.extend_from_slice(&((a.data.len() * size) as u64).to_le_bytes());
        for &v in &a.data {
            match f.precision {
                Precision::F32 => out.extend_from_slice(&(v as f32).to_le_bytes()),
                Precision::F64 => out.extend_from_slice(&v.to_le_bytes()),
            }
        }
    }
    out.extend_from_slice(tail);
    out
}

fn parse(bytes: &[u8]) -> Result<Fields, String> {
    let app = find(bytes, b"<AppendedData", 0).ok_or("no <AppendedData> element")?;
    let header = std::str::from_utf8(&bytes[..app]).map_err(|_| "XML header is not UTF-8")?;
    let app_end = find(bytes, b">", app).ok_or("unterminated <AppendedData> tag")?;
    let app_tag =
        std::str::from_utf8(&bytes[app..app_end]).map_err(|_| "bad <AppendedData> tag")?;
    expect(app_tag, "encoding", "raw")?;
    let mark = find(bytes, b"_", app_end).ok_or("no '_' starting the appended data")?;
    if !bytes[app_end + 1..mark].iter().all(u8::is_ascii_whitespace) {
        return Err("unexpected bytes before the appended data".into());
    }
    let data = &bytes[mark + 1..];

    let file = tag(header, "VTKFile")?;
    expect(file, "type", "ImageData")?;
    expect(file, "byte_order", "LittleEndian")?;
    expect(file, "header_type", "UInt64")?;
    let image = tag(header, "ImageData")?;
    let ext: Vec<usize> = numbers(req(image, "WholeExtent")?, 6)?;
    if ext[0] != 0 || ext[2] != 0 || ext[4] != 0 || ext[5] != 1 {
        return Err(format!("unsupported WholeExtent {ext:?}"));
    }
    let (nx, ny) = (ext[1], ext[3]);
    let cells = nx.checked_mul(ny).ok_or("grid too large")?;
    let spacing: Vec<f64> = numbers(req(image, "Spacing")?, 3)?;
    if spacing[0] != spacing[1] {
        return Err(format!("non-square cells {spacing:?}"));
    }
    let origin: Vec<f64> = numbers(req(image, "Origin")?, 3)?;

    let start = header.find("<CellData").ok_or("no <CellData> element")?;
    let end = header
        .find("</CellData>")
        .ok_or("unterminated <CellData>")?;
    let mut rest = header.get(start..end).ok_or("malformed <CellData>")?;
    let mut precision = None;
    let mut arrays = Vec::new();
    while let Some(i) = rest.find("<DataArray") {
        let len = rest[i..].find('>').ok_or("unterminated <DataArray> tag")?;
        let (array, p) = parse_array(&rest[i..i + len], cells, data)?;
        if precision.is_some_and(|q| q != p) {
            return Err("arrays of mixed precision".into());
        }
        precision = Some(p);
        arrays.push(array);
        rest = &rest[i + len..];
    }
    Ok(Fields {
        nx,
        ny,
        spacing: spacing[0],
        origin: [origin[0], origin[1]],
        precision: precision.unwrap_or(Precision::F64),
        arrays,
    })
}

fn parse_array(tag: &str, cells: usize, data: &[u8]) -> Result<(FieldArray, Precision), String> {
    let name = req(tag, "Name")?.to_string();
    let precision = match req(tag, "type")? {
        "Float32" => Precision::F32,
        "Float64" => Precision::F64,
        other => return Err(format!("array \"{name}\": unsupported type {other}")),
    };
    expect(tag, "format", "appended")?;
    let components: usize = match attr(tag, "NumberOfComponents") {
        Some(c) => numbers(c, 1)?[0],
        None => 1,
    };
    let offset: usize = numbers(req(tag, "offset")?, 1)?[0];
    let size = value_size(precision);
    let nbytes = cells
        .checked_mul(components)
        .and_then(|n| n.checked_mul(size))
        .ok_or_else(|| format!("array \"{name}\" is too large"))?;
    let short = || format!("array \"{name}\": appended data is truncated");
    let block = data.get(offset..).ok_or_else(short)?;
    let count = block.get(..8).ok_or_else(short)?;
    let count = u64::from_le_bytes(count.try_into().map_err(|_| short())?);
    if count != nbytes as u64 {
        return Err(format!(
            "array \"{name}\": block has {count} bytes, expected {nbytes}"
        ));
    }
    let raw = block[8..].get(..nbytes).ok_or_else(short)?;
    let values = match precision {
        Precision::F32 => raw
            .chunks_exact(4)
            .map(|c| f64::from(f32::from_le_bytes([c[0], c[1], c[2], c[3]])))
            .collect(),
        Precision::F64 => raw
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("chunk of 8")))
            .collect(),
    };
    let array = FieldArray {
        name,
        components,
        data: values,
    };
    Ok((array, precision))
}

/// Index of the first `needle` in `hay` at or after `from`.
fn find(hay: &[u8], needle: &[u8], from: usize) -> Option<usize> {
    hay.get(from..)?
        .windows(needle.len())
        .position(|w| w == needle)
        .map(|i| i + from)
}

/// The opening tag `<name ...` (without the closing `>`).
fn tag<'a>(header: &'a str, name: &str) -> Result<&'a str, String> {
    let start = header
        .find(&format!("<{name} "))
        .ok_or_else(|| format!("no <{name}> element"))?;
    let len = header[start..]
        .find('>')
        .ok_or_else(|| format!("unterminated <{name}> tag"))?;
    Ok(&header[start..start + len])
}

/// The value of attribute `name` in `tag`, which must follow whitespace
/// so that e.g. `type` does not match inside `header_type`.
fn attr<'a>(tag: &'a str, name: &str) -> Option<&'a str> {
    let key = format!("{name}=\"");
    let mut from = 0;
    while let Some(i) = tag[from..].find(&key) {
        let at = from + i;
        let start = at + key.len();
        if tag[..at].ends_with(char::is_whitespace) {
            let len = tag[start..].find('"')?;
            return Some(&tag[start..start + len]);
        }
        from = start;
    }
    None
}

fn req<'a>(tag: &'a str, name: &str) -> Result<&'a str, String> {
    attr(tag, name).ok_or_else(|| format!("missing attribute {name} in {tag}>"))
}

fn expect(tag: &str, name: &str, want: &str) -> Result<(), String> {
    match req(tag, name)? {
        v if v == want => Ok(()),
        v => Err(format!("{name}=\"{v}\" is not supported (need \"{want}\")")),
    }
}

fn numbers<T: std::str::FromStr>(s: &str, n: usize) -> Result<Vec<T>, String> {
    let v: Vec<T> = s
        .split_whitespace()
        .map(|w| w.parse().map_err(|_| format!("bad number {w:?} in {s:?}")))
        .collect::<Result<_, _>>()?;
    if v.len() != n {
        return Err(format!("expected {n} numbers, got {s:?}"));
    }
    Ok(v)
}
