//! How much memory a run will take, estimated before anything is allocated, so that a case too
//! large for this machine is refused as bad input (exit 2) instead of aborting on a failed
//! allocation ("memory allocation of … bytes failed"), and a generated `[scene]` is refused
//! before the generator runs.

use super::Precision;
use crate::lattice::Q;

/// Bytes per cell of a run: the populations, the streaming scratch copy and the guard's
/// snapshot (3 × Q values, src/fluid/cpu.rs, src/backend.rs), the solid fractions (geometry and
/// output copy, 2 × f32) and the output fields (density, velocity, viscosity, shear rate as
/// f64, yielded and solid flags: 42 B) with their copies in the writers (the VTK fields and
/// their encoding, the frames): [`OUTPUT_BYTES_PER_CELL`].
pub fn bytes_per_cell(precision: Precision) -> u64 {
    let value = match precision {
        Precision::F32 => 4,
        Precision::F64 => 8,
    };
    3 * Q as u64 * value + 8 + OUTPUT_BYTES_PER_CELL
}

/// The outputs' share of a cell. Measured: cases/rockfill_large.toml (2.05e6 cells, 14 130
/// discs, f32, CPU) peaked at 751 MB resident, 367 B per cell with its discs, where 64 B of
/// output slack estimated 180 B; 256 B brings the estimate to 372 B per cell.
pub const OUTPUT_BYTES_PER_CELL: u64 = 256;

/// Bytes per disc, or per disc-sized bin of the scene generator's packing grid: the DEM disc
/// and its snapshot (2 × ~120 B), contact history, cell-list entries and output rows.
pub const BYTES_PER_DISC: u64 = 1024;

/// The memory this machine can still give (`MemAvailable` of /proc/meminfo), when known.
pub fn available_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
}

/// Estimated bytes of a run of `cells` cells and `discs` discs.
pub fn estimate_bytes(cells: u128, discs: u128, precision: Precision) -> u128 {
    cells
        .saturating_mul(bytes_per_cell(precision) as u128)
        .saturating_add(discs.saturating_mul(BYTES_PER_DISC as u128))
}

/// `Err(reason)` when the estimate exceeds the available memory; the reason gives both.
pub fn check_fits(cells: u128, discs: u128, precision: Precision) -> Result<(), String> {
    let need = estimate_bytes(cells, discs, precision);
    match available_bytes() {
        Some(have) if need > have as u128 => Err(format!(
            "{cells} cells{} need about {} of memory ({} B per cell{}), but {} is available",
            if discs > 0 {
                format!(" and up to {discs} discs")
            } else {
                String::new()
            },
            gib(need),
            bytes_per_cell(precision),
            if discs > 0 {
                format!(", {BYTES_PER_DISC} B per disc")
            } else {
                String::new()
            },
            gib(have as u128)
        )),
        _ => Ok(()),
    }
}

/// Peak resident memory of this process so far (`VmHWM` of /proc/self/status), when known.
pub fn peak_host_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = text.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
}

/// The estimate as `check` prints it: total, per cell and per disc, and what is available.
pub fn describe(cells: u128, discs: u128, precision: Precision) -> String {
    let need = estimate_bytes(cells, discs, precision);
    format!(
        "  memory estimate: {} ({cells} cells × {} B + {discs} discs × {BYTES_PER_DISC} B); available {}",
        gib(need),
        bytes_per_cell(precision),
        available_bytes().map_or("unknown".to_string(), |b| gib(b as u128))
    )
}

/// Bytes in GiB from 1 GiB up, else in MiB: "2.0 GiB", "3.1 MiB".
pub fn gib(bytes: u128) -> String {
    let b = bytes as f64;
    if b >= (1u64 << 30) as f64 {
        format!("{:.1} GiB", b / (1u64 << 30) as f64)
    } else {
        format!("{:.1} MiB", b / (1u64 << 20) as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn estimate_scales_with_cells_and_precision() {
        // 3 · 9 · 4 + 264 = 372 B per f32 cell, 3 · 9 · 8 + 264 = 480 B per f64 cell.
        assert_eq!(bytes_per_cell(Precision::F32), 372);
        assert_eq!(bytes_per_cell(Precision::F64), 480);
        assert_eq!(estimate_bytes(1000, 2, Precision::F32), 372_000 + 2048);
        assert_eq!(estimate_bytes(u128::MAX, 1, Precision::F32), u128::MAX);
        // 2^60 cells exceed any machine; 100 cells fit on any.
        if available_bytes().is_some() {
            let e = check_fits(1 << 60, 0, Precision::F32).unwrap_err();
            assert!(e.contains("GiB") && e.contains("available"), "{e}");
        }
        assert!(check_fits(100, 1, Precision::F64).is_ok());
    }
}
