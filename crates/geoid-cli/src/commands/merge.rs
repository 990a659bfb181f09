//! `geoid merge`: the combined files of a pass folder written in shards, once every view is
//! there.

use std::path::PathBuf;

use anyhow::Result;
use geoid_core::consensus::file as consensus_file;
use geoid_core::io::photos::list_images;

use geoid_method::shard::merge;

/// Checks that DIR holds every view (each made with the same settings) and writes
/// DIR/views.json and DIR/predictions.safetensors from them.
#[derive(clap::Args)]
pub struct Args {
    /// The pass folder the shards of `geoid predict` or `geoid guide` wrote into.
    #[arg(value_name = "DIR")]
    pub dir: PathBuf,
    /// The photos of an unguided pass: one view per image, in name order.
    #[arg(long, value_name = "DIR", required_unless_present = "consensus")]
    pub images: Option<PathBuf>,
    /// The consensus file of a guided pass: its views, in its order.
    #[arg(long, value_name = "FILE", conflicts_with = "images")]
    pub consensus: Option<PathBuf>,
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    let (names, command) = match (&a.images, &a.consensus) {
        (Some(images), _) => (
            list_images(images)?.into_iter().map(|i| i.name).collect(),
            format!("geoid predict --images {}", images.display()),
        ),
        (None, Some(c)) => (
            consensus_file::read(c)?
                .views
                .into_iter()
                .map(|v| v.name)
                .collect::<Vec<String>>(),
            format!("geoid guide --consensus {} --images IMAGES", c.display()),
        ),
        (None, None) => {
            anyhow::bail!("give --images (an unguided pass) or --consensus (a guided pass)")
        }
    };
    let produce = |missing: &[String]| {
        format!(
            "{command} --out {} --view-names {} (and the other views' settings)",
            a.dir.display(),
            missing.join(",")
        )
    };
    let m = merge(&a.dir, &names, None, &produce)?;
    eprintln!(
        "{}: all {} views present{}",
        a.dir.display(),
        m.views,
        if m.safetensors {
            "; views.json and predictions.safetensors written"
        } else {
            ""
        }
    );
    Ok(())
}
