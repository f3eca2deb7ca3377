//! Writes the seed corpora: `fuzz-seeds DIR [SHARED_MESHES]` puts each target's seeds in
//! `DIR/<target>/` (what `scripts/fuzz.sh` hands cargo-fuzz).

use anyhow::Context;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let dir = std::path::PathBuf::from(
        args.next()
            .context("usage: fuzz-seeds DIR [SHARED_MESHES]")?,
    );
    let mut seeds = hestia_fuzz::seeds::built_in();
    if let Some(shared) = args.next() {
        seeds.extend(hestia_fuzz::seeds::shared_meshes(std::path::Path::new(
            &shared,
        )));
    }
    for s in &seeds {
        let d = dir.join(s.target);
        std::fs::create_dir_all(&d).with_context(|| d.display().to_string())?;
        std::fs::write(d.join(&s.name), &s.bytes).with_context(|| s.name.clone())?;
    }
    println!("{} seeds in {}", seeds.len(), dir.display());
    Ok(())
}
