//! A clip's factorization on disk, every file written to a temporary name and renamed:
//!
//! | path | what |
//! |---|---|
//! | `env/<frame>.png` | I_env |
//! | `agent/<frame>.png` | I_agent: RGBA, the agent's pixels on black, alpha = the mask |
//! | `mask/<frame>.png` | M_agent: 8-bit grey, 255 = agent |
//! | `grid/<frame>.png` | raw \| mask \| env \| env with the dot, under a banner naming the frame and the inpainter |
//! | `points.csv` | `frame,x,y,inpainter,context`: the agent's top-most point (empty when no mask), the context frames |
//! | `env.mp4`, `grid.mp4` | with `--out-video`: env and the grids as H.264 ([`crate::pipeline::video::VideoWriter`]) |
//!
//! Every PNG names its inpainter in its `Description` text chunk. `points.csv` is written last, so
//! its presence marks a finished clip (`vidm batch` resumes by it).

use super::label::{banner, stack};
use crate::pipeline::factor::{FactorError, Factored};
use crate::pipeline::image::{Point, Rgb8};
use crate::pipeline::output::{grid, write_atomically, WriteError};
use crate::pipeline::run_files::RunFiles;
use crate::pipeline::Clip;
use std::path::{Path, PathBuf};

pub const ENV_DIR: &str = "env";
pub const AGENT_DIR: &str = "agent";
pub const MASK_DIR: &str = "mask";
pub const GRID_DIR: &str = "grid";
pub const POINTS_FILE: &str = "points.csv";
/// With `--out-video`: env and the grids.
pub const VIDEO_FILES: [&str; 2] = ["env.mp4", "grid.mp4"];

/// The per-frame folders with their files' roles in [`RunFiles`].
const FRAME_DIRS: [(&str, &str); 4] = [(ENV_DIR, "env PNG"), (AGENT_DIR, "agent PNG"), (MASK_DIR, "mask PNG"), (GRID_DIR, "grid PNG")];

/// Frame `name`'s PNG in `folder` (one of the per-frame folders) under `out`.
pub fn frame_file(out: &Path, folder: &str, name: &str) -> PathBuf {
    out.join(folder).join(format!("{name}.png"))
}

/// Adds the files the layout above makes under `out` for frames `names` to `files`' outputs, with
/// `videos` the two videos.
pub fn outputs(files: &mut RunFiles, out: &Path, names: &[String], videos: bool) {
    for name in names {
        FRAME_DIRS.iter().for_each(|&(folder, role)| _ = files.output(role, frame_file(out, folder, name)));
    }
    files.output("points.csv", out.join(POINTS_FILE));
    if videos {
        VIDEO_FILES.iter().for_each(|v| _ = files.output("--out-video file", out.join(v)));
    }
}

/// Column captions of [`factor_grid`].
const COLUMNS: [&str; 4] = ["raw", "mask", "env", "env + dot"];

/// Writes an 8-bit PNG (`color` = Grayscale, Rgb or Rgba) with `description` in a text chunk.
pub fn save_labelled_png(
    path: &Path,
    width: usize,
    height: usize,
    color: png::ColorType,
    data: &[u8],
    description: &str,
) -> Result<(), WriteError> {
    write_atomically(path, |tmp| {
        let file = std::fs::File::create(tmp)?;
        let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), width as u32, height as u32);
        encoder.set_color(color);
        encoder.set_depth(png::BitDepth::Eight);
        // fdeflate: several times faster than zlib level 6 for a slightly larger file; writing four
        // PNGs per frame is otherwise the slowest stage of a batch.
        encoder.set_compression(png::Compression::Fast);
        encoder.add_text_chunk("Software".into(), format!("vidm {}", env!("CARGO_PKG_VERSION")))?;
        encoder.add_text_chunk("Description".into(), description.into())?;
        let mut writer = encoder.write_header()?;
        writer.write_image_data(data)?;
        Ok(writer.finish()?)
    })
}

pub fn save_labelled_rgb(path: &Path, img: &Rgb8, description: &str) -> Result<(), WriteError> {
    save_labelled_png(path, img.width, img.height, png::ColorType::Rgb, &img.data, description)
}

/// raw | mask | env | env with the dot, under a banner: `<name>: <description>`, then the captions.
pub fn factor_grid(f: &Factored, name: &str, description: &str) -> Rgb8 {
    let mask = f.mask.to_image();
    let tiles = grid(&[vec![&f.raw, &mask, &f.env, &f.abstraction]]);
    let tile = f.raw.width;
    let captions = COLUMNS.iter().enumerate().map(|(i, c)| (i * tile, c.to_string())).collect();
    stack(&banner(tiles.width, tile / 128, &[vec![(0, format!("{name}: {description}"))], captions]), &tiles)
}

/// `points.csv` of a clip: one row per frame from its order (context, then the target) and its
/// point, `names` indexed by the frames' clip indices (fields quoted by the `csv` crate where they
/// need it).
pub fn points_csv<'a>(names: &[String], rows: impl IntoIterator<Item = (&'a [usize], Option<Point>)>, inpainter: &str) -> String {
    let mut csv = csv::Writer::from_writer(Vec::new());
    let rows = rows.into_iter().map(|(order, point)| {
        let (x, y) = point.map_or((String::new(), String::new()), |p| (p.x.to_string(), p.y.to_string()));
        let (target, context) = order.split_last().expect("an order ends with its target");
        let context: Vec<&str> = context.iter().map(|&i| names[i].as_str()).collect();
        [names[*target].clone(), x, y, inpainter.to_string(), context.join(" ")]
    });
    for row in std::iter::once(["frame", "x", "y", "inpainter", "context"].map(String::from)).chain(rows) {
        csv.write_record(&row).expect("writing CSV to memory cannot fail");
    }
    String::from_utf8(csv.into_inner().expect("an in-memory writer flushes")).expect("the fields are UTF-8")
}

/// Writes one frame's env, agent, mask and grid PNGs under `out` as `<name>.png`; returns the grid's path.
pub fn write_frame(out: &Path, name: &str, f: &Factored, grid: &Rgb8, description: &str) -> Result<PathBuf, WriteError> {
    let (w, h) = (f.env.width, f.env.height);
    save_labelled_rgb(&frame_file(out, ENV_DIR, name), &f.env, description)?;
    save_labelled_png(&frame_file(out, AGENT_DIR, name), w, h, png::ColorType::Rgba, &f.agent.to_rgba(), description)?;
    save_labelled_png(&frame_file(out, MASK_DIR, name), w, h, png::ColorType::Grayscale, &f.agent.alpha, description)?;
    let grid_path = frame_file(out, GRID_DIR, name);
    save_labelled_rgb(&grid_path, grid, description)?;
    Ok(grid_path)
}

/// Writes `points.csv` (see [`points_csv`]): the mark of a finished clip, so written last.
pub fn write_points<'a>(
    out: &Path,
    names: &[String],
    rows: impl IntoIterator<Item = (&'a [usize], Option<Point>)>,
    inpainter: &str,
) -> Result<(), WriteError> {
    let csv = points_csv(names, rows, inpainter);
    write_atomically(&out.join(POINTS_FILE), |tmp| Ok(std::fs::write(tmp, csv)?))
}

/// Writes the layout above under `out` for frames `factored` of `clip`; `inpainter` is the short
/// id, `description` the line for people. Returns the grid paths. Writes nothing when an output
/// would be one of the clip's files ([`Clip::sources`]).
pub fn write_factored(
    out: &Path,
    clip: &Clip,
    factored: &[Factored],
    inpainter: &str,
    description: &str,
) -> Result<Vec<PathBuf>, FactorError> {
    let names = &clip.names;
    let mut files = RunFiles { inputs: clip.sources.clone(), outputs: Vec::new() };
    outputs(&mut files, out, names, false);
    files.check()?;
    let mut grids = Vec::with_capacity(factored.len());
    for f in factored {
        let name = &names[f.target()];
        grids.push(write_frame(out, name, f, &factor_grid(f, name, description), description)?);
    }
    write_points(out, names, factored.iter().map(|f| (f.order.as_slice(), f.point)), inpainter)?;
    Ok(grids)
}

/// Whether `out` holds a finished clip (its `points.csv`).
pub fn is_finished(out: &Path) -> bool {
    out.join(POINTS_FILE).is_file()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::factor::AgentLayer;
    use crate::pipeline::image::Mask;

    fn factored(order: Vec<usize>, point: Option<Point>) -> Factored {
        let img = Rgb8 { width: 1, height: 1, data: vec![0; 3] };
        let mask = Mask { width: 1, height: 1, data: vec![point.is_some()] };
        let agent = AgentLayer::new(&img, &mask);
        Factored { order, raw: img.clone(), env: img.clone(), agent, mask, point, abstraction: img }
    }

    #[test]
    fn points_csv_quotes_fields_when_needed() {
        let names: Vec<String> = ["a,b", "say \"hi\"", "frame_2"].map(String::from).to_vec();
        let rows = [factored(vec![1, 2, 0], Some(Point { x: 3, y: 4 })), factored(vec![0, 2, 1], None)];
        let csv = points_csv(&names, rows.iter().map(|f| (f.order.as_slice(), f.point)), "vidm");
        assert_eq!(
            csv,
            "frame,x,y,inpainter,context\n\"a,b\",3,4,vidm,\"say \"\"hi\"\" frame_2\"\n\"say \"\"hi\"\"\",,,vidm,\"a,b frame_2\"\n"
        );
    }
}
