//! Loading map files: the shell side of `common::formats`. This module reads the bytes (and,
//! for a Nav2 YAML, its image next to it) and lets the pure parsers in `common` decode them.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use common::RiskGrid;
use common::formats::{asc, movingai, nav2, rpm};

pub use common::formats::LoadOptions;

/// The map formats, by file extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapFormat {
    /// Moving AI `.map`.
    MovingAi,
    /// ESRI ASCII grid `.asc`.
    Asc,
    /// ROS / Nav2 `.yaml` (or `.yml`) plus its image.
    Nav2,
    /// riskplan's `.rpm`.
    Rpm,
}

impl MapFormat {
    /// The format of a path, from its extension (case-insensitive).
    pub fn of_path(path: &Path) -> anyhow::Result<Self> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .unwrap_or_default();
        Ok(match ext.as_str() {
            "map" => Self::MovingAi,
            "asc" => Self::Asc,
            "yaml" | "yml" => Self::Nav2,
            "rpm" => Self::Rpm,
            _ => bail!(
                "{}: unknown map format {:?}: expected .map (Moving AI), .asc (ESRI ASCII grid), .yaml (Nav2) or .rpm (riskplan)",
                path.display(),
                ext
            ),
        })
    }
}

/// Reads and decodes a map file; the format comes from the extension.
///
/// Options a format does not use are reported in the log rather than silently dropped:
/// `cell_size_m` only applies to `.map` files, the others carry their own cell size.
pub fn load_map_file(path: &Path, opts: &LoadOptions) -> anyhow::Result<RiskGrid> {
    load_map(path, opts).map(|m| m.grid)
}

/// A loaded map and what the loader took from the options.
#[derive(Debug)]
pub struct LoadedMap {
    pub grid: RiskGrid,
    /// Whether the flyable cells got `uniform_risk`: Moving AI maps and trinary Nav2 maps
    /// have no risk values of their own, the other formats carry risk-costs.
    pub uses_uniform_risk: bool,
}

/// [`load_map_file`], also saying whether the map used the uniform risk.
pub fn load_map(path: &Path, opts: &LoadOptions) -> anyhow::Result<LoadedMap> {
    if path.is_dir() {
        bail!("{}: is a directory, not a map file", path.display());
    }
    let format = MapFormat::of_path(path)?;
    let bytes =
        std::fs::read(path).with_context(|| format!("cannot read map file {}", path.display()))?;
    let name = path.display().to_string();
    if opts.cell_size_m.is_some() && format != MapFormat::MovingAi {
        tracing::warn!(
            "{name}: --cell-size-m is ignored: only Moving AI .map files lack a cell size"
        );
    }
    let (grid, uses_uniform_risk) = match format {
        MapFormat::MovingAi => (movingai::parse_map(&bytes, &name, opts)?, true),
        MapFormat::Asc => (asc::parse(&bytes, &name, opts)?.grid, false),
        MapFormat::Rpm => (rpm::parse(&bytes, &name, opts)?, false),
        MapFormat::Nav2 => {
            let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
            let map = nav2::parse(&bytes, &name, opts, |image| {
                let p = resolve_image(&dir, image);
                std::fs::read(&p).map_err(|e| format!("cannot read {}: {e}", p.display()))
            })?;
            for w in &map.meta.warnings {
                tracing::warn!("{w}");
            }
            (map.grid, map.meta.mode == nav2::Mode::Trinary)
        }
    };
    tracing::debug!(
        "{name}: {} x {} cells of {} m, {} no-fly",
        grid.width(),
        grid.height(),
        grid.cell_size_m(),
        grid.no_fly_count()
    );
    Ok(LoadedMap {
        grid,
        uses_uniform_risk,
    })
}

/// A Nav2 image path is relative to the YAML's directory unless absolute.
fn resolve_image(yaml_dir: &Path, image: &str) -> PathBuf {
    let p = Path::new(image);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        yaml_dir.join(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn format_from_extension() {
        assert_eq!(
            MapFormat::of_path(Path::new("a/b.MAP")).unwrap(),
            MapFormat::MovingAi
        );
        assert_eq!(
            MapFormat::of_path(Path::new("x.yml")).unwrap(),
            MapFormat::Nav2
        );
        let e = MapFormat::of_path(Path::new("x.tif")).unwrap_err();
        assert!(e.to_string().contains("unknown map format \"tif\""), "{e}");
    }

    #[test]
    fn nav2_image_is_resolved_next_to_the_yaml() {
        let dir = std::env::temp_dir().join(format!("riskplan-maps-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let grid = RiskGrid::uniform(3, 2, 0.5, 0.3).unwrap();
        let files = nav2::write(&grid, "img.pgm", nav2::WriteMode::Scale);
        std::fs::write(dir.join("m.yaml"), &files.yaml).unwrap();
        std::fs::write(dir.join("img.pgm"), &files.pgm).unwrap();
        let g = load_map_file(&dir.join("m.yaml"), &LoadOptions::default()).unwrap();
        assert_eq!((g.width(), g.height(), g.cell_size_m()), (3, 2, 0.5));
        let uses = |name: &str| {
            load_map(&dir.join(name), &LoadOptions::default())
                .unwrap()
                .uses_uniform_risk
        };
        assert!(!uses("m.yaml"), "a scale-mode map has risk-costs");
        let trinary = nav2::write(&grid, "img.pgm", nav2::WriteMode::Trinary);
        std::fs::write(dir.join("t.yaml"), &trinary.yaml).unwrap();
        assert!(uses("t.yaml"));
        std::fs::write(
            dir.join("x.map"),
            "type octile\nheight 1\nwidth 2\nmap\n..\n",
        )
        .unwrap();
        assert!(uses("x.map"));
        std::fs::write(dir.join("x.asc"), asc::write(&grid, 0.0, 0.0)).unwrap();
        assert!(!uses("x.asc"));
        let e = load_map_file(&dir, &LoadOptions::default()).unwrap_err();
        assert_eq!(
            format!("{e:#}"),
            format!("{}: is a directory, not a map file", dir.display())
        );
        std::fs::remove_file(dir.join("img.pgm")).unwrap();
        let e = load_map_file(&dir.join("m.yaml"), &LoadOptions::default()).unwrap_err();
        let msg = format!("{e:#}");
        assert!(
            msg.contains("m.yaml: line 1: image \"img.pgm\": cannot read"),
            "{msg}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
