//! A clip folder pair factorized through the library's one settings type, every output written as
//! raw planes: the Rust front end of the four-way parity test (bindings/python/tests/test_front_ends.py)
//! and a starting point for Rust callers.
//!
//! Usage: `factorize_clip FRAMES MASKS OUT [setting=value ...]` with settings `weights`, `config`,
//! `steps`, `eta`, `seed`, `batch`, `dilation`, `dot_radius`, `dot_colour` (`r,g,b`) and `fps`.
//! Writes `OUT/<frame>.<plane>` for the planes env, agent, alpha, mask, raw and abstraction, and
//! `OUT/points.txt` (one `x y` or `-` line per frame).

use std::path::{Path, PathBuf};
use vidm::pipeline::factor::settings::{FactorizerSettings, ModelWeights};

fn settings(pairs: &[String]) -> Result<FactorizerSettings, Box<dyn std::error::Error>> {
    let mut s = FactorizerSettings::default();
    for pair in pairs {
        let (key, value) = pair.split_once('=').ok_or_else(|| format!("{pair}: expected setting=value"))?;
        match key {
            "weights" => s.weights = ModelWeights::File(PathBuf::from(value)),
            "config" => s.config = Some(PathBuf::from(value)),
            "steps" => s.steps = Some(value.parse()?),
            "eta" => s.eta = Some(value.parse()?),
            "seed" => s.seed = value.parse()?,
            "batch" => s.batch = value.parse()?,
            "dilation" => s.dilation = value.parse()?,
            "dot_radius" => s.dot.radius = value.parse()?,
            "fps" => s.fps = Some(value.parse()?),
            "dot_colour" => {
                let rgb: Vec<u8> = value.split(',').map(str::parse).collect::<Result<_, _>>()?;
                s.dot.colour = rgb.try_into().map_err(|_| format!("{pair}: expected r,g,b"))?;
            }
            _ => return Err(format!("{key}: not a setting of this example").into()),
        }
    }
    Ok(s)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [frames, masks, out, pairs @ ..] = args.as_slice() else {
        return Err("usage: factorize_clip FRAMES MASKS OUT [setting=value ...]".into());
    };
    let settings = settings(pairs)?;
    let mut factorizer = settings.build()?;
    let clip = factorizer.load_clip(Path::new(frames), Path::new(masks))?;
    let factored = factorizer.factorize_clip(&clip, settings.clip_fps(), &mut |_, _| {})?;
    let out = Path::new(out);
    std::fs::create_dir_all(out)?;
    let mut points = String::new();
    for f in &factored {
        let mask = f.mask.to_plane();
        let planes: [(&str, &[u8]); 6] = [
            ("env", &f.env.data),
            ("agent", &f.agent.rgb.data),
            ("alpha", &f.agent.alpha),
            ("mask", &mask),
            ("raw", &f.raw.data),
            ("abstraction", &f.abstraction.data),
        ];
        for (plane, bytes) in planes {
            std::fs::write(out.join(format!("{}.{plane}", f.target())), bytes)?;
        }
        points += &f.point.map_or("-\n".to_string(), |p| format!("{} {}\n", p.x, p.y));
    }
    std::fs::write(out.join("points.txt"), points)?;
    Ok(())
}
