//! EXR files: one lightmap frame (half-float RGB, ZIP) with its header attributes, a sequence
//! written in parallel, and reading one back.

use super::*;

/// EXR text attributes hold Latin-1 only: other characters become `\u{…}` escapes.
pub(super) fn exr_text(s: &str) -> Text {
    let mut out = String::with_capacity(s.len());
    for ch in s.chars() {
        if (ch as u32) < 256 {
            out.push(ch);
        } else {
            out.push_str(&format!("\\u{{{:x}}}", ch as u32));
        }
    }
    Text::new_or_none(&out).unwrap_or_else(|| Text::new_or_panic("?"))
}

/// One EXR lightmap frame: half-float RGB, ZIP (16 scanlines), with the header attributes
/// `sthr:object`, `sthr:frame`, `sthr:frameIndex`, `sthr:time`, `sthr:units`, the frame rate,
/// and `extra` (name, text) pairs. Written to a temporary file in the same folder, then renamed.
///
/// # Errors
/// [`Error::Io`].
#[allow(clippy::too_many_arguments)]
pub fn write_exr(
    path: &Path,
    rgb: &[f32],
    width: usize,
    height: usize,
    object: &str,
    frame: i64,
    frame_index: usize,
    time: f64,
    fps: f64,
    extra: &[(String, String)],
) -> Result<()> {
    if rgb.len() != width * height * 3 {
        return Err(Error::io(
            path,
            "pixel buffer does not match the image size",
        ));
    }
    let mut attrs = LayerAttributes::named("");
    attrs.software_name = Some(exr_text(concat!("sthr ", env!("CARGO_PKG_VERSION"))));
    if fps.is_finite() && fps > 0.0 {
        attrs.frames_per_second = Some(((fps * 1000.0).round() as i32, 1000));
    }
    let other = &mut attrs.other;
    other.insert(
        exr_text("sthr:object"),
        AttributeValue::Text(exr_text(object)),
    );
    other.insert(
        exr_text("sthr:frame"),
        AttributeValue::I32(i32::try_from(frame).unwrap_or(i32::MAX)),
    );
    other.insert(
        exr_text("sthr:frameIndex"),
        AttributeValue::I32(i32::try_from(frame_index).unwrap_or(i32::MAX)),
    );
    other.insert(exr_text("sthr:time"), AttributeValue::F64(time));
    other.insert(
        exr_text("sthr:units"),
        AttributeValue::Text(exr_text("radiance W sr^-1 m^-2, linear RGB")),
    );
    for (k, v) in extra {
        other.insert(
            exr_text(&format!("sthr:{k}")),
            AttributeValue::Text(exr_text(v)),
        );
    }
    let max = half::f16::MAX.to_f32();
    let to_half = |x: f32| {
        half::f16::from_f32(if x.is_finite() {
            x.clamp(0.0, max)
        } else {
            0.0
        })
    };
    let pixels = SpecificChannels::rgb(|pos: Vec2<usize>| {
        let j = height - 1 - pos.y(); // EXR row 0 is the top (v = 1)
        let t = (j * width + pos.x()) * 3;
        (to_half(rgb[t]), to_half(rgb[t + 1]), to_half(rgb[t + 2]))
    });
    let encoding = Encoding {
        compression: Compression::ZIP16,
        blocks: Blocks::ScanLines,
        line_order: LineOrder::Increasing,
    };
    let image = Image::from_layer(Layer::new((width, height), attrs, encoding, pixels));
    let dir = path.parent().unwrap_or_else(|| Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let written = std::fs::File::create(&tmp)
        .map_err(|e| Error::io(&tmp, e))
        .and_then(|f| {
            image
                .write()
                .non_parallel()
                .to_unbuffered(f)
                .map_err(|e| Error::io(&tmp, e))
        })
        .and_then(|()| std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e)));
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// Options of [`write_sequence`].
#[derive(Debug, Clone, Default)]
pub struct SequenceOptions {
    /// Frame indices to write (0-based); `None` = all frames.
    pub frames: Option<Vec<usize>>,
    /// Extra header attributes (name, text), written as `sthr:<name>` (e.g. the settings JSON).
    pub header: Vec<(String, String)>,
}

/// Rasterise object `object` with `plan` at every frame and write
/// `<folder>/<object>.<frame:04>.exr` (frame = Blender frame number), in parallel over frames.
/// The folder is created if needed. Returns the paths written, in frame order.
///
/// No object name can leave `folder`: names go through [`safe_name`] (no separators, no
/// leading dot), and the result is checked to be a plain file name. The names of all the
/// solution's objects are checked with [`check_file_names`] first, so that no object's files
/// overwrite another's, on any system.
///
/// # Errors
/// [`Error::Io`]; [`Error::InvalidSettings`] for an out-of-range object or frame index or a
/// negative frame number; [`Error::InvalidFileName`] or [`Error::FileNameClash`] (see
/// [`check_file_names`]).
pub fn write_sequence(
    solution: &Solution,
    object: usize,
    plan: &Plan,
    folder: &Path,
    options: &SequenceOptions,
) -> Result<Vec<PathBuf>> {
    if object >= solution.object_count() {
        return Err(invalid("object", object, "out of range"));
    }
    let frames = solution.frames();
    let indices: Vec<usize> = match &options.frames {
        Some(f) => f.clone(),
        None => (0..frames.count).collect(),
    };
    if let Some(&bad) = indices.iter().find(|&&f| f >= frames.count) {
        return Err(invalid("frame index", bad, "out of range"));
    }
    check_file_names((0..solution.object_count()).map(|o| solution.object_name(o)))?;
    let name = solution.object_name(object);
    let files: Vec<String> = indices
        .iter()
        .map(|&f| file_name(name, frames.start + f as i64))
        .collect::<Result<_>>()?;
    for f in &files {
        let p = Path::new(f);
        let plain = p.components().count() == 1
            && matches!(p.components().next(), Some(std::path::Component::Normal(_)));
        if !plain {
            return Err(Error::io(
                folder.join(f),
                "lightmap file name is not a plain name",
            ));
        }
    }
    std::fs::create_dir_all(folder).map_err(|e| Error::io(folder, e))?;
    let stats_json = serde_json::to_string(solution.stats()).unwrap_or_default();
    let mut header = options.header.clone();
    header.push(("stats".to_string(), stats_json));
    indices
        .par_iter()
        .zip(files.par_iter())
        .map(|(&f, file)| {
            let rgb = plan.evaluate(solution, object, f);
            let path = folder.join(file);
            write_exr(
                &path,
                &rgb,
                plan.width,
                plan.height,
                name,
                frames.start + f as i64,
                f,
                frames.time(f),
                frames.fps,
                &header,
            )?;
            Ok(path)
        })
        .collect()
}

/// An EXR image read back by [`read_exr`].
#[derive(Debug, Clone)]
pub struct ExrImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// RGB, f32, row-major from row 0 = v = 0 (the file's bottom row).
    pub rgb: Vec<f32>,
    /// The `sthr:` header attributes as (name, value as text), sorted.
    pub attributes: Vec<(String, String)>,
}

/// Read an RGB(A) EXR file.
///
/// # Errors
/// [`Error::Io`] when the file cannot be read or has no RGB layer.
pub fn read_exr(path: &Path) -> Result<ExrImage> {
    let image = read_first_rgba_layer_from_file(
        path,
        |res, _| {
            (
                res.width(),
                res.height(),
                vec![0.0f32; res.width() * res.height() * 3],
            )
        },
        |px: &mut (usize, usize, Vec<f32>), pos, (r, g, b, _a): (f32, f32, f32, f32)| {
            let (w, h) = (px.0, px.1);
            let t = ((h - 1 - pos.y()) * w + pos.x()) * 3;
            px.2[t] = r;
            px.2[t + 1] = g;
            px.2[t + 2] = b;
        },
    )
    .map_err(|e| Error::io(path, e))?;
    let mut attrs = Vec::new();
    for (k, v) in &image.layer_data.attributes.other {
        let key = k.to_string();
        if !key.starts_with("sthr:") {
            continue;
        }
        let value = match v {
            AttributeValue::Text(t) => t.to_string(),
            AttributeValue::I32(i) => i.to_string(),
            AttributeValue::F32(x) => x.to_string(),
            AttributeValue::F64(x) => x.to_string(),
            _ => continue,
        };
        attrs.push((key, value));
    }
    attrs.sort();
    let (width, height, rgb) = image.layer_data.channel_data.pixels;
    Ok(ExrImage {
        width,
        height,
        rgb,
        attributes: attrs,
    })
}
