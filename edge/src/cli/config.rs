//! `vibe-edge config`: the commented example, or a configuration checked as `run` would.

use std::path::PathBuf;

use crate::config;

/// Arguments of `vibe-edge config`.
#[derive(clap::Args, Debug)]
#[command(group(clap::ArgGroup::new("what").required(true)))]
pub struct ConfigArgs {
    /// Print the commented default configuration (every key documented).
    #[arg(long, group = "what")]
    pub example: bool,
    /// Check a configuration file and print it resolved, or one line naming the bad key.
    #[arg(long, value_name = "edge.toml", group = "what")]
    pub check: Option<PathBuf>,
}

/// `vibe-edge config`.
pub fn run(args: &ConfigArgs) -> anyhow::Result<()> {
    if args.example {
        vibe_shared::out!("{}", config::EXAMPLE)?;
        return Ok(());
    }
    if let Some(path) = &args.check {
        let l = config::load(path)?;
        // What `run` would check before starting: the files must be there now, not at 3 a.m.
        let appearance = crate::pipeline::preflight(&l)?;
        vibe_shared::outln!("{}: ok", path.display())?;
        vibe_shared::outln!("source: {}", l.source_spec().name().display())?;
        vibe_shared::outln!("export folder: {}", l.export_dir().display())?;
        vibe_shared::outln!(
            "camera: {}",
            l.camera_path().map_or_else(|| "none (image space)".into(), |p| p.display().to_string())
        )?;
        match appearance {
            Some(a) => vibe_shared::outln!(
                "appearance: {} ({}; {} floats; max cosine {} from {})",
                a.model.display(),
                a.families.join(", "),
                a.dim,
                a.max_cosine,
                a.max_cosine_from
            )?,
            None => vibe_shared::outln!("appearance: off")?,
        }
    }
    Ok(())
}
