//! `.npy` files of grid samples: `--save-samples` (OUT/samples_….npy, written by
//! `sthr::output::write_npy_f32`) and reading an `--external-reference`; little-endian float32 in
//! C order only.

use super::args::{BenchArgs, Config};
use anyhow::{bail, Context, Result};
use std::path::Path;

/// `--save-samples`: OUT/samples_<label>_o<order>_<threshold>.npy.
pub(super) fn save_samples(
    args: &BenchArgs,
    cfg: &Config,
    grid: &[f32],
    frames: usize,
    np: usize,
) -> Result<()> {
    if !args.save_samples {
        return Ok(());
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let path = args.out.join(format!(
        "samples_{}_o{}_{}.npy",
        cfg.label, cfg.order, cfg.threshold
    ));
    sthr::output::write_npy_f32(&path, &[frames, np, 3], grid)
        .with_context(|| format!("writing {}", path.display()))
}

/// Read a little-endian float32 C-order .npy file: (shape, data).
pub(super) fn read_npy_f32(path: &Path) -> Result<(Vec<usize>, Vec<f32>)> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        bail!("{}: not a .npy file", path.display());
    }
    let (hlen, start) = match bytes[6] {
        1 => (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => bail!("{}: unsupported .npy version {v}", path.display()),
    };
    let header = std::str::from_utf8(bytes.get(start..start + hlen).context("short header")?)
        .context("header is not text")?;
    if !header.contains("'<f4'") || header.contains("'fortran_order': True") {
        bail!(
            "{}: expected little-endian float32 in C order, header {header}",
            path.display()
        );
    }
    let shape_txt = header
        .split("'shape':")
        .nth(1)
        .and_then(|s| s.split('(').nth(1))
        .and_then(|s| s.split(')').next())
        .context("no shape in the header")?;
    let shape: Vec<usize> = shape_txt
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().context("bad shape"))
        .collect::<Result<_>>()?;
    let n: usize = shape.iter().product();
    let body = &bytes[start + hlen..];
    if body.len() != 4 * n {
        bail!(
            "{}: {} data bytes, expected {}",
            path.display(),
            body.len(),
            4 * n
        );
    }
    let data = body
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok((shape, data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_round_trip() {
        // What the solver's writer writes, this reader reads back.
        let path = std::env::temp_dir().join(format!("sthr-bench-npy-{}.npy", std::process::id()));
        let data: Vec<f32> = (0..2 * 3 * 3).map(|i| i as f32 * 0.5 - 1.0).collect();
        sthr::output::write_npy_f32(&path, &[2, 3, 3], &data).expect("writing");
        let bytes = std::fs::read(&path).expect("reading back");
        // Header padded so that the data starts at a multiple of 64 bytes.
        assert_eq!((bytes.len() - 4 * data.len()) % 64, 0);
        let (shape, back) = read_npy_f32(&path).expect("reading");
        let _ = std::fs::remove_file(&path);
        assert_eq!(shape, vec![2, 3, 3]);
        assert_eq!(back, data);
    }
}
