//! SVG figures of `twip reproduce`.

use std::path::Path;
use twip_model::Params;

pub fn write_all(_p: &Params, _dt: f64, dir: &Path) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    Err("figures are not implemented yet".into())
}
