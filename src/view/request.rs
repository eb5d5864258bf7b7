//! A frame request: `/frame?pose=..&fx=..&fy=..&cx=..&cy=..&width=..&height=..&t=..&output=..&format=..`.
//! `pose` is the world-to-camera matrix's top 3 x 4, row-major (OpenCV axes,
//! as camera files); intrinsics in pixels of a `width` x `height` image,
//! pixel centres at (i + 0.5, j + 0.5); `t` in [0, 1]; `output` rgb, alpha,
//! depth (median depth as colours), normal, mesh (the nearest timestamp's
//! TSDF mesh, grey) or centres (the surfels' centres in their colours);
//! `format` jpeg (default) or png.
use crate::camera::Camera;
use glam::{DMat4, DVec4};

/// The largest frame side served.
pub const MAX_SIDE: u32 = 4096;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Output {
    Rgb,
    Alpha,
    Depth,
    Normal,
    Mesh,
    Centres,
}

impl Output {
    /// The rasterizer planes (`splat::channel`, from the first) the output
    /// reads: only those are read back.
    pub fn planes(self) -> usize {
        use crate::splat::channel;
        match self {
            Output::Rgb => channel::BLUE + 1,
            Output::Alpha => channel::ALPHA + 1,
            Output::Depth => channel::MEDIAN_DEPTH + 1,
            Output::Normal => channel::NORMAL + 3,
            Output::Mesh | Output::Centres => 0,
        }
    }
}

#[derive(Clone, Debug)]
pub struct FrameRequest {
    pub camera: Camera,
    pub time: f64,
    pub output: Output,
    pub jpeg: bool,
}

/// The page's description of a camera: what `pose` and the intrinsics take.
pub fn camera_json(c: &Camera) -> serde_json::Value {
    let m = c.world_to_camera;
    let pose: Vec<f64> = (0..3)
        .flat_map(|r| (0..4).map(move |k| m.col(k)[r]))
        .collect();
    serde_json::json!({
        "width": c.width, "height": c.height,
        "fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy,
        "pose": pose,
    })
}

/// The world-to-camera matrix of `pose`: its top 3 x 4, row-major.
fn pose(text: &str) -> Result<DMat4, String> {
    let p: Vec<f64> = text
        .split(',')
        .map(|x| x.parse::<f64>().ok().filter(|v| v.is_finite()))
        .collect::<Option<_>>()
        .filter(|p: &Vec<f64>| p.len() == 12)
        .ok_or(
            "pose is not 12 finite numbers (the world-to-camera matrix's top 3 x 4, row-major)",
        )?;
    let row = |r: usize| DVec4::new(p[4 * r], p[4 * r + 1], p[4 * r + 2], p[4 * r + 3]);
    Ok(DMat4::from_cols(row(0), row(1), row(2), DVec4::W).transpose())
}

/// A query's `key=value` pairs.
fn fields(query: &str) -> Result<std::collections::HashMap<&str, &str>, String> {
    let mut fields = std::collections::HashMap::new();
    for pair in query.split('&').filter(|p| !p.is_empty()) {
        let (key, value) = pair
            .split_once('=')
            .ok_or_else(|| format!("{pair:?} is not key=value"))?;
        fields.insert(key, value);
    }
    Ok(fields)
}

/// A query's `t` in [0, 1] (0 when it has none).
pub fn time(query: &str) -> Result<f64, String> {
    time_of(&fields(query)?)
}

fn time_of(fields: &std::collections::HashMap<&str, &str>) -> Result<f64, String> {
    let Some(v) = fields.get("t") else {
        return Ok(0.0);
    };
    let t = v
        .parse::<f64>()
        .ok()
        .filter(|x| x.is_finite())
        .ok_or_else(|| format!("t={v} is not a finite number"))?;
    if !(0.0..=1.0).contains(&t) {
        return Err(format!("t={t} is outside [0, 1]"));
    }
    Ok(t)
}

impl FrameRequest {
    pub fn parse(query: &str) -> Result<Self, String> {
        let fields = fields(query)?;
        let get = |key: &str| {
            fields
                .get(key)
                .copied()
                .ok_or_else(|| format!("missing {key}"))
        };
        let number = |key: &str| -> Result<f64, String> {
            let v = get(key)?;
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| format!("{key}={v} is not a finite number"))
        };
        let size = |key: &str| -> Result<u32, String> {
            let v = get(key)?;
            v.parse::<u32>()
                .ok()
                .filter(|s| (1..=MAX_SIDE).contains(s))
                .ok_or_else(|| format!("{key}={v} is not a size in 1..={MAX_SIDE}"))
        };
        let world_to_camera = pose(get("pose")?)?;
        let camera = Camera {
            width: size("width")?,
            height: size("height")?,
            fx: number("fx")?,
            fy: number("fy")?,
            cx: number("cx")?,
            cy: number("cy")?,
            world_to_camera,
        };
        crate::data::check_camera(&camera, std::path::Path::new("/frame"), "camera")
            .map_err(|e| e.to_string())?;
        let time = time_of(&fields)?;
        let output = match fields.get("output").copied().unwrap_or("rgb") {
            "rgb" => Output::Rgb,
            "alpha" => Output::Alpha,
            "depth" => Output::Depth,
            "normal" => Output::Normal,
            "mesh" => Output::Mesh,
            "centres" => Output::Centres,
            other => {
                return Err(format!(
                    "output={other} (rgb, alpha, depth, normal, mesh or centres)"
                ))
            }
        };
        let jpeg = match fields.get("format").copied().unwrap_or("jpeg") {
            "jpeg" => true,
            "png" => false,
            other => return Err(format!("format={other} (jpeg or png)")),
        };
        Ok(Self {
            camera,
            time,
            output,
            jpeg,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_read_back_the_camera_the_page_was_given() {
        let c = Camera::look_at(
            glam::DVec3::new(3.0, 1.0, 2.0),
            glam::DVec3::ZERO,
            glam::DVec3::Z,
            64,
            48,
            0.7,
        );
        let j = camera_json(&c);
        let pose: Vec<String> = j["pose"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.to_string())
            .collect();
        let query = format!(
            "pose={}&fx={}&fy={}&cx={}&cy={}&width=64&height=48&t=0.25&output=depth&format=png",
            pose.join(","),
            c.fx,
            c.fy,
            c.cx,
            c.cy
        );
        let r = FrameRequest::parse(&query).unwrap();
        assert_eq!(r.camera, c);
        assert_eq!((r.time, r.output, r.jpeg), (0.25, Output::Depth, false));
        for (bad, why) in [
            ("pose=1,2,3", "pose is not 12"),
            (&query.replace("width=64", "width=0"), "width=0"),
            (&query.replace("t=0.25", "t=2"), "t=2 is outside"),
            (&query.replace("output=depth", "output=mush"), "output=mush"),
            (&query.replace("fx=", "fx=nan&x="), "fx=nan"),
            ("garbage", "not key=value"),
        ] {
            let e = FrameRequest::parse(bad).unwrap_err();
            assert!(e.contains(why), "{bad}: {e}");
        }
    }
}
