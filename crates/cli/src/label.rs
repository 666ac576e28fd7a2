//! `itertag label`: the browser labelling tool.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use itertag_label::{LabelError, LabelOptions, LabelServer};

/// Label real images in the browser: mark which candidates are markers and
/// give them ids.
///
/// Starts a local web server over a dataset folder and prints its address;
/// open it in a browser. A folder of bare images is fine: labels.json
/// (itertag-dataset/1, poses null, entries "labelled": false until you
/// label them) is created when missing, with --config copied to
/// constellation.json; images added to the folder later are appended. The
/// page shows one image at a time with every candidate highlighted: choose
/// an id (keys 1..9), click its candidate; click a marked candidate to
/// unmark it; Shift+click places the id where no candidate is. With
/// --model (a bundle from `itertag train`) verified identifications are
/// offered as pre-labels with ids; with --filter the filter's kept
/// candidates are highlighted. Every change is saved to labels.json at once
/// (atomically); two tabs cannot undo each other's changes. When enough
/// train images are labelled, `itertag train --dataset DIR` trains a model.
/// Stop with Ctrl-C.
#[derive(Args)]
#[command(
    after_help = "Example setup: render a dataset first, from the repository root, with\n`itertag synth --config configs/knuckle.json --out datasets/knuckle --images 400`.\n\nExample:\n  itertag label --dataset datasets/knuckle\n\nA folder of your own images needs its config the first time:\n`itertag label --dataset DIR --config FILE` (labels.json is then made in DIR)."
)]
pub(crate) struct LabelArgs {
    /// Dataset folder: images (PNG, JPEG, TIFF; sub-folders too), with or
    /// without labels.json.
    #[arg(long, value_name = "DIR")]
    dataset: PathBuf,
    /// Constellation config; required when the folder has no labels.json.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Model bundle folder (`itertag train`) for pre-labels with ids.
    #[arg(long, value_name = "DIR", conflicts_with = "filter")]
    model: Option<PathBuf>,
    /// Candidate filter (`itertag train-filter`) for pre-labels.
    #[arg(long, value_name = "FILE")]
    filter: Option<PathBuf>,
    /// Address to bind; other than loopback exposes your images to the
    /// network.
    #[arg(long, default_value = "127.0.0.1")]
    host: String,
    /// Port (0: any free port).
    #[arg(long, default_value_t = 8341)]
    port: u16,
}

pub(crate) fn run(args: &LabelArgs) -> Result<()> {
    let host = if args.host.contains(':') && !args.host.starts_with('[') {
        format!("[{}]", args.host)
    } else {
        args.host.clone()
    };
    let server = LabelServer::start(&LabelOptions {
        dataset: args.dataset.clone(),
        config: args.config.clone(),
        filter: args.filter.clone(),
        model: args.model.clone(),
        address: format!("{host}:{}", args.port),
    })
    .map_err(|e| match (e, &args.model) {
        (LabelError::Bundle(e), Some(model)) => crate::bundle::explain(model, e),
        (e, _) => e.into(),
    })?;
    for line in server.cleaned() {
        eprintln!("note: {line}");
    }
    if server.added() > 0 {
        eprintln!(
            "added {} new images to {}",
            server.added(),
            args.dataset.join("labels.json").display()
        );
    }
    println!(
        "itertag label: {} images; open {}",
        server.images(),
        server.url()
    );
    std::io::stdout().flush()?;
    server.wait();
    Ok(())
}
