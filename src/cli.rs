//! Parsing shared by the command-line jobs.
use crate::data::Format;

/// `--background`: black, white or r,g,b in [0, 1].
pub fn parse_color(s: &str) -> Result<[f32; 3], String> {
    match s {
        "black" => Ok([0.0; 3]),
        "white" => Ok([1.0; 3]),
        _ => {
            let v: Vec<f32> = s
                .split(',')
                .map(|x| x.trim().parse::<f32>())
                .collect::<Result<_, _>>()
                .map_err(|_| format!("--background {s:?}: black, white or r,g,b"))?;
            match v.as_slice() {
                [r, g, b] if v.iter().all(|x| (0.0..=1.0).contains(x)) => Ok([*r, *g, *b]),
                _ => Err(format!("--background {s:?}: three values in [0, 1]")),
            }
        }
    }
}

/// `--background` for training: `auto` is white for D-NeRF, black otherwise.
pub fn parse_background(s: &str, format: Format) -> Result<[f32; 3], String> {
    match s {
        "auto" => Ok(if format == Format::DNerf {
            [1.0; 3]
        } else {
            [0.0; 3]
        }),
        _ => parse_color(s),
    }
}
