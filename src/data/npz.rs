//! A small reader for .npz files of float arrays (numpy.savez: a zip of
//! stored .npy entries), enough for init_pt_cld.npz.
use super::DataError;
use std::path::Path;

pub struct NpzArray {
    pub name: String,
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

fn u16_at(b: &[u8], at: usize) -> Option<usize> {
    Some(u16::from_le_bytes(b.get(at..at + 2)?.try_into().ok()?) as usize)
}

fn u32_at(b: &[u8], at: usize) -> Option<usize> {
    Some(u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?) as usize)
}

/// Every float32/float64 array in the file (float64 converted to f32).
pub fn read_npz_f32(path: &Path) -> Result<Vec<NpzArray>, DataError> {
    let bytes = std::fs::read(path).map_err(|source| DataError::Io {
        path: path.into(),
        source,
    })?;
    let bad = |problem: String| DataError::Invalid {
        path: path.into(),
        problem,
    };
    let mut arrays = Vec::new();
    let mut at = 0;
    while u32_at(&bytes, at) == Some(0x0403_4b50) {
        let truncated = || bad("truncated zip entry".into());
        let method = u16_at(&bytes, at + 8).ok_or_else(truncated)?;
        let size = u32_at(&bytes, at + 18).ok_or_else(truncated)?;
        let name_len = u16_at(&bytes, at + 26).ok_or_else(truncated)?;
        let extra = u16_at(&bytes, at + 28).ok_or_else(truncated)?;
        let name_bytes = bytes
            .get(at + 30..at + 30 + name_len)
            .ok_or_else(truncated)?;
        let name = String::from_utf8_lossy(name_bytes)
            .trim_end_matches(".npy")
            .to_string();
        let start = at + 30 + name_len + extra;
        if method != 0 {
            return Err(bad(format!(
                "entry {name} is compressed (numpy.savez_compressed); re-save it with numpy.savez"
            )));
        }
        let npy = bytes.get(start..start + size).ok_or_else(truncated)?;
        arrays.push(read_npy(npy, &name).map_err(|p| bad(format!("entry {name}: {p}")))?);
        at = start + size;
    }
    if arrays.is_empty() {
        return Err(bad("not a .npz file (no zip entries)".into()));
    }
    Ok(arrays)
}

fn read_npy(b: &[u8], name: &str) -> Result<NpzArray, String> {
    if b.get(..6) != Some(b"\x93NUMPY") {
        return Err("not a .npy array".into());
    }
    let (header_len, header_at) = match b.get(6) {
        Some(1) => (u16_at(b, 8).ok_or("truncated header")?, 10),
        Some(2) | Some(3) => (u32_at(b, 8).ok_or("truncated header")?, 12),
        _ => return Err("unknown .npy version".into()),
    };
    let header = std::str::from_utf8(
        b.get(header_at..header_at + header_len)
            .ok_or("truncated header")?,
    )
    .map_err(|_| "header is not text")?;
    let field = |key: &str| -> Option<&str> {
        let i = header.find(&format!("'{key}'"))?;
        Some(header[i + key.len() + 2..].trim_start_matches([':', ' ']))
    };
    let descr = field("descr").ok_or("no descr")?;
    let width = if descr.starts_with("'<f4'") {
        4
    } else if descr.starts_with("'<f8'") {
        8
    } else {
        return Err(format!(
            "dtype {} (only little-endian float32/float64)",
            &descr[..descr.find(',').unwrap_or(descr.len())]
        ));
    };
    if field("fortran_order").is_some_and(|v| v.starts_with("True")) {
        return Err("Fortran-ordered arrays are not supported".into());
    }
    let shape_text = field("shape").ok_or("no shape")?;
    let inner = &shape_text
        [shape_text.find('(').ok_or("bad shape")? + 1..shape_text.find(')').ok_or("bad shape")?];
    let shape: Vec<usize> = inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().map_err(|_| format!("bad shape ({inner})")))
        .collect::<Result<_, _>>()?;
    let count: usize = shape.iter().product();
    let data_at = header_at + header_len;
    let raw = b
        .get(data_at..data_at + count * width)
        .ok_or_else(|| format!("{count} values declared, the data is shorter"))?;
    let data = if width == 4 {
        raw.chunks(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect()
    } else {
        raw.chunks(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()) as f32)
            .collect()
    };
    Ok(NpzArray {
        name: name.into(),
        shape,
        data,
    })
}
