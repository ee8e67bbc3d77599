//! The built-in city: a seeded, deterministic synthetic town used by the demo and the tests
//! when no real data is given.
//!
//! Layout (all in world metres, then painted by cell centre):
//! - a street grid with irregular spacing (70-130 m) and wider avenues every fourth line;
//! - perimeter blocks: rows of buildings 10-16 m deep along each block's edges around a
//!   courtyard, each lot with its own height; taller commercial buildings and a few towers
//!   (above the default 60 m flight altitude: obstacles) downtown, houses towards the edges,
//!   warehouses beyond the river;
//! - a river crossed by every street (bridges), parks, a central plaza, a stadium;
//! - a hospital with a heliport no-fly circle;
//! - crowd hotspots: extra outdoor density at the plaza, the stadium and a few crossings;
//! - population by land use with the NHAPS time-of-day profile at `hour`.
//!
//! Only [`SplitMix64`] supplies randomness and only deterministic arithmetic is used, so the
//! same parameters give a byte-identical map on every machine.

use super::InputError;
use super::MAX_BUILD_CELLS;
use super::casualty::ModelParams;
use super::layers::{LandUse, LandUseTable, Landmark, Layers, World};
use super::population::TimeProfile;
use super::profile::UavProfile;
use super::raster::{GridShape, fill_disc, fill_rect};
use crate::geo::GeoRef;
use crate::grid::Point;
use crate::rng::SplitMix64;

/// Parameters of the built-in city.
#[derive(Debug, Clone, PartialEq)]
pub struct CityParams {
    pub width_m: f64,
    pub height_m: f64,
    pub cell_size_m: f64,
    pub seed: u64,
    /// Local hour of day for the population.
    pub hour: f64,
    /// Where the south-west corner is placed (for geo-referenced exports). The default puts
    /// the synthetic town at Turin, the city of the paper's Fig. 8.
    pub geo: Option<GeoRef>,
    pub profile: UavProfile,
    pub params: ModelParams,
}

impl Default for CityParams {
    fn default() -> Self {
        Self {
            width_m: 2000.0,
            height_m: 1500.0,
            cell_size_m: 5.0,
            seed: 1,
            hour: 12.0,
            geo: Some(GeoRef::new(45.0500, 7.6500)),
            profile: UavProfile::builtin_default(),
            params: ModelParams::default(),
        }
    }
}

/// One line of the street grid: centre coordinate and width.
#[derive(Debug, Clone, Copy)]
struct Street {
    at: f64,
    width: f64,
}

fn street_lines(len: f64, rng: &mut SplitMix64) -> Vec<Street> {
    let mut v = Vec::new();
    let mut pos = rng.range_f64(35.0, 70.0);
    let phase = rng.below(4);
    let mut k = 0u64;
    while pos < len - 35.0 {
        let avenue = (k + phase).is_multiple_of(4);
        let width = if avenue {
            20.0
        } else {
            rng.range_f64(8.0, 12.0)
        };
        v.push(Street { at: pos, width });
        pos += rng.range_f64(70.0, 130.0);
        k += 1;
    }
    v
}

/// Block extents between consecutive street lines (and the map edges).
fn spans(lines: &[Street], len: f64) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut start = 0.0;
    for s in lines {
        let end = s.at - s.width / 2.0;
        if end - start > 1.0 {
            out.push((start, end));
        }
        start = s.at + s.width / 2.0;
    }
    if len - start > 1.0 {
        out.push((start, len));
    }
    out
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum BlockKind {
    Plaza,
    Stadium,
    Hospital,
    Park,
    Downtown,
    Residential,
    Industrial,
}

struct Painter<'a> {
    layers: &'a mut Layers,
}

impl Painter<'_> {
    fn rect(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, lu: LandUse, height: f32) {
        let shape = self.layers.shape;
        let l = &mut *self.layers;
        fill_rect(shape, x0, y0, x1, y1, |i| {
            l.land_use[i] = lu;
            l.building_height_m[i] = height;
        });
    }
}

/// Builds the city, checking the parameters.
pub fn try_builtin_city(p: &CityParams) -> Result<World, InputError> {
    let src = "built-in city";
    for (field, v) in [
        ("width_m", p.width_m),
        ("height_m", p.height_m),
        ("cell_size_m", p.cell_size_m),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(InputError::field(
                src,
                field,
                format!("must be a positive number of metres, got {v}"),
            ));
        }
    }
    let cols = (p.width_m / p.cell_size_m).round();
    let rows = (p.height_m / p.cell_size_m).round();
    if cols < 1.0 || rows < 1.0 || cols * rows > MAX_BUILD_CELLS as f64 {
        return Err(InputError::field(
            src,
            "width_m, height_m, cell_size_m",
            format!(
                "{} x {} m in cells of {} m give {cols:e} x {rows:e} cells: from 1 x 1 to \
                 {MAX_BUILD_CELLS} cells in all (about 22 bytes each to build)",
                p.width_m, p.height_m, p.cell_size_m
            ),
        ));
    }
    let shape = GridShape::new(cols as u32, rows as u32, p.cell_size_m);
    let (w, h) = (shape.width_m(), shape.height_m());
    let mut layers = Layers::new(shape, p.geo);
    let mut rng = SplitMix64::new(p.seed);
    let xs = street_lines(w, &mut rng);
    let ys = street_lines(h, &mut rng);
    let bx = spans(&xs, w);
    let by = spans(&ys, h);

    // Block kinds. Special blocks are the ones nearest given anchor points.
    let centre = Point::new(w / 2.0, h / 2.0);
    let mut kinds = vec![BlockKind::Residential; bx.len() * by.len()];
    let block_center = |k: usize| {
        let (i, j) = (k % bx.len(), k / bx.len());
        Point::new((bx[i].0 + bx[i].1) / 2.0, (by[j].0 + by[j].1) / 2.0)
    };
    let nearest = |target: Point, taken: &[BlockKind]| {
        (0..taken.len())
            .filter(|&k| taken[k] == BlockKind::Residential)
            .min_by(|&a, &b| {
                block_center(a)
                    .dist(target)
                    .total_cmp(&block_center(b).dist(target))
            })
    };
    let river_x = |y: f64| w * 0.86 + 0.03 * w * (y / h * std::f64::consts::TAU).sin();
    let half_diag = 0.5 * w.hypot(h);
    for (k, kind) in kinds.iter_mut().enumerate() {
        let c = block_center(k);
        if c.x_m > river_x(c.y_m) + 40.0 {
            *kind = BlockKind::Industrial;
        } else if c.dist(centre) < 0.25 * half_diag {
            *kind = BlockKind::Downtown;
        }
    }
    let mut landmarks = Vec::new();
    let mut special = |kinds: &mut Vec<BlockKind>, name: &str, target: Point, kind: BlockKind| {
        // Downtown blocks may be converted too; only other specials are protected.
        let saved: Vec<BlockKind> = kinds.clone();
        let mut view: Vec<BlockKind> = saved
            .iter()
            .map(|k| match k {
                BlockKind::Downtown | BlockKind::Residential => BlockKind::Residential,
                other => *other,
            })
            .collect();
        if let Some(b) = nearest(target, &view) {
            view[b] = kind;
            kinds[b] = kind;
            let c = block_center(b);
            landmarks.push(Landmark {
                name: name.to_string(),
                x_m: c.x_m,
                y_m: c.y_m,
            });
        }
    };
    special(&mut kinds, "central_plaza", centre, BlockKind::Plaza);
    special(
        &mut kinds,
        "stadium",
        Point::new(0.2 * w, 0.72 * h),
        BlockKind::Stadium,
    );
    special(
        &mut kinds,
        "hospital",
        Point::new(0.68 * w, 0.28 * h),
        BlockKind::Hospital,
    );
    for (n, (fx, fy)) in [(0.35, 0.25), (0.6, 0.78), (0.12, 0.3)]
        .into_iter()
        .enumerate()
    {
        let jitter = (rng.range_f64(-0.05, 0.05), rng.range_f64(-0.05, 0.05));
        special(
            &mut kinds,
            &format!("park_{n}"),
            Point::new((fx + jitter.0) * w, (fy + jitter.1) * h),
            BlockKind::Park,
        );
    }

    let mut painter = Painter {
        layers: &mut layers,
    };
    // Ground: every block starts as yard.
    painter.rect(0.0, 0.0, w, h, LandUse::Yard, 0.0);
    let mut hotspots: Vec<(Point, f64, f64)> = Vec::new();
    for (k, kind) in kinds.iter().enumerate() {
        let (i, j) = (k % bx.len(), k / bx.len());
        let (x0, x1) = bx[i];
        let (y0, y1) = by[j];
        let c = block_center(k);
        match kind {
            BlockKind::Plaza => {
                painter.rect(x0, y0, x1, y1, LandUse::Plaza, 0.0);
                // A fountain and trees.
                painter.rect(
                    c.x_m - 8.0,
                    c.y_m - 8.0,
                    c.x_m + 8.0,
                    c.y_m + 8.0,
                    LandUse::Water,
                    0.0,
                );
                hotspots.push((c, 0.4 * (x1 - x0).min(y1 - y0), 0.025));
            }
            BlockKind::Stadium => {
                painter.rect(x0, y0, x1, y1, LandUse::Plaza, 0.0);
                let (mx, my) = ((x1 - x0) * 0.22, (y1 - y0) * 0.22);
                painter.rect(x0 + mx, y0 + my, x1 - mx, y1 - my, LandUse::Park, 0.0);
                // Roof over the stands on two sides (below flight altitude).
                painter.rect(x0, y0, x1, y0 + my * 0.6, LandUse::Commercial, 28.0);
                painter.rect(x0, y1 - my * 0.6, x1, y1, LandUse::Commercial, 28.0);
            }
            BlockKind::Hospital => {
                painter.rect(x0, y0, x1, y1, LandUse::Yard, 0.0);
                let (mx, my) = ((x1 - x0) * 0.15, (y1 - y0) * 0.15);
                painter.rect(
                    x0 + mx,
                    y0 + my,
                    x1 - mx,
                    y1 - my,
                    LandUse::Commercial,
                    32.0,
                );
            }
            BlockKind::Park => {
                painter.rect(x0, y0, x1, y1, LandUse::Park, 0.0);
                for _ in 0..3 {
                    let (tx, ty) = (rng.range_f64(x0, x1), rng.range_f64(y0, y1));
                    let r = rng.range_f64(8.0, 20.0);
                    painter.rect(tx - r, ty - r, tx + r, ty + r, LandUse::Forest, 0.0);
                }
            }
            BlockKind::Downtown | BlockKind::Residential | BlockKind::Industrial => {
                perimeter_block(
                    &mut painter,
                    &mut rng,
                    *kind,
                    (x0, y0, x1, y1),
                    c.dist(centre) / half_diag,
                );
            }
        }
    }
    // The river, then the streets over it (bridges).
    for j in 0..shape.height {
        let y = (j as f64 + 0.5) * shape.cell_size_m;
        let rx = river_x(y);
        painter.rect(
            rx - 30.0,
            j as f64 * shape.cell_size_m,
            rx + 30.0,
            (j + 1) as f64 * shape.cell_size_m,
            LandUse::Water,
            0.0,
        );
    }
    for s in &xs {
        painter.rect(
            s.at - s.width / 2.0,
            0.0,
            s.at + s.width / 2.0,
            h,
            LandUse::Street,
            0.0,
        );
    }
    for s in &ys {
        painter.rect(
            0.0,
            s.at - s.width / 2.0,
            w,
            s.at + s.width / 2.0,
            LandUse::Street,
            0.0,
        );
    }
    // Busy crossings of avenues.
    let av_x: Vec<&Street> = xs.iter().filter(|s| s.width >= 20.0).collect();
    let av_y: Vec<&Street> = ys.iter().filter(|s| s.width >= 20.0).collect();
    if !av_x.is_empty() && !av_y.is_empty() {
        for _ in 0..3 {
            let a = av_x[rng.below(av_x.len() as u64) as usize];
            let b = av_y[rng.below(av_y.len() as u64) as usize];
            hotspots.push((Point::new(a.at, b.at), 25.0, 0.08));
        }
    }

    let table = LandUseTable::default();
    layers.derive_from_land_use(&table);
    // Hotspots add outdoor people (dome profile) on non-building cells.
    for (c, r, peak) in &hotspots {
        let l = &mut layers;
        fill_disc(shape, *c, *r, |i, d| {
            if !l.land_use[i].is_building() && l.land_use[i] != LandUse::Water {
                l.density[i] += (peak * (1.0 - (d / r).powi(2))) as f32;
            }
        });
    }
    // Heliport no-fly circle around the hospital.
    if let Some(hosp) = landmarks.iter().find(|l| l.name == "hospital") {
        let c = Point::new(hosp.x_m, hosp.y_m);
        let l = &mut layers;
        fill_disc(shape, c, 120.0, |i, _| l.no_fly[i] = true);
    }
    landmarks.push(Landmark {
        name: "river".into(),
        x_m: river_x(h / 2.0),
        y_m: h / 2.0,
    });
    let mut world = World::new(layers, p.profile.clone(), p.params.clone());
    world.land_use_table = table;
    world.time_profile = TimeProfile::nhaps_default();
    world.hour = p.hour;
    world.landmarks = landmarks;
    world.validate(src)?;
    Ok(world)
}

/// Buildings around the edges of a block, each lot with its own height.
fn perimeter_block(
    p: &mut Painter,
    rng: &mut SplitMix64,
    kind: BlockKind,
    b: (f64, f64, f64, f64),
    dn: f64,
) {
    let (x0, y0, x1, y1) = b;
    let depth = rng.range_f64(10.0, 16.0);
    let lot = |p: &mut Painter, rng: &mut SplitMix64, r: (f64, f64, f64, f64)| {
        if rng.next_f64() < 0.08 {
            return; // a gap (yard)
        }
        let (lu, hgt) = match kind {
            BlockKind::Downtown => {
                let lu = if rng.next_f64() < 0.35 {
                    LandUse::Retail
                } else {
                    LandUse::Commercial
                };
                let hgt = if rng.next_f64() < 0.10 {
                    rng.range_f64(65.0, 120.0)
                } else {
                    rng.range_f64(18.0, 45.0)
                };
                (lu, hgt)
            }
            BlockKind::Industrial => (LandUse::Industrial, rng.range_f64(6.0, 15.0)),
            _ => {
                let top = 24.0 - 12.0 * dn.min(1.0);
                (LandUse::Residential, rng.range_f64(9.0, top.max(10.0)))
            }
        };
        p.rect(r.0, r.1, r.2, r.3, lu, hgt.round() as f32);
    };
    let (bw, bh) = (x1 - x0, y1 - y0);
    if bw < 2.0 * depth + 10.0 || bh < 2.0 * depth + 10.0 {
        lot(p, rng, b);
        return;
    }
    // Bottom and top rows, split along x; left and right rows between them, split along y.
    for (ya, yb) in [(y0, y0 + depth), (y1 - depth, y1)] {
        let mut x = x0;
        while x < x1 {
            let len = rng.range_f64(15.0, 35.0);
            let xe = if x1 - (x + len) < 12.0 { x1 } else { x + len };
            lot(p, rng, (x, ya, xe, yb));
            x = xe;
        }
    }
    for (xa, xb) in [(x0, x0 + depth), (x1 - depth, x1)] {
        let mut y = y0 + depth;
        while y < y1 - depth {
            let len = rng.range_f64(15.0, 35.0);
            let ye = if y1 - depth - (y + len) < 12.0 {
                y1 - depth
            } else {
                y + len
            };
            lot(p, rng, (xa, y, xb, ye));
            y = ye;
        }
    }
}

/// Builds the city. Panics on impossible parameters (use [`try_builtin_city`] for input
/// that comes from users).
pub fn builtin_city(params: &CityParams) -> World {
    match try_builtin_city(params) {
        Ok(w) => w,
        Err(e) => panic!("built-in city: {e}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bytes(g: &crate::grid::RiskGrid) -> Vec<u8> {
        g.values().iter().flat_map(|v| v.to_le_bytes()).collect()
    }

    #[test]
    fn same_seed_same_bytes_other_seed_differs() {
        let p = CityParams::default();
        let a = builtin_city(&p);
        let b = builtin_city(&p);
        assert_eq!(a, b);
        let (ga, gb) = (a.risk_grid(), b.risk_grid());
        assert_eq!(bytes(&ga), bytes(&gb));
        let c = builtin_city(&CityParams {
            seed: 2,
            ..p.clone()
        })
        .risk_grid();
        assert_ne!(bytes(&ga), bytes(&c));
        assert_eq!((ga.width(), ga.height(), ga.cell_size_m()), (400, 300, 5.0));
        assert_eq!(ga.geo(), p.geo.as_ref());
    }

    #[test]
    fn city_has_its_parts() {
        let w = builtin_city(&CityParams::default());
        let l = &w.layers;
        let count = |lu: LandUse| l.land_use.iter().filter(|&&x| x == lu).count();
        let n = l.len() as f64;
        for (lu, lo, hi) in [
            (LandUse::Street, 0.08, 0.35),
            (LandUse::Residential, 0.10, 0.6),
            (LandUse::Commercial, 0.01, 0.3),
            (LandUse::Park, 0.003, 0.2),
            (LandUse::Water, 0.01, 0.1),
            (LandUse::Industrial, 0.005, 0.2),
            (LandUse::Plaza, 0.002, 0.1),
        ] {
            let f = count(lu) as f64 / n;
            assert!(f > lo && f < hi, "{lu:?}: {f}");
        }
        for name in ["central_plaza", "stadium", "hospital", "park_0", "river"] {
            assert!(w.landmark(name).is_some(), "{name}");
        }
        // The hospital's heliport is a no-fly circle of 120 m: about pi 120^2 / 25 cells.
        let nf = l.no_fly.iter().filter(|&&b| b).count() as f64;
        let want = std::f64::consts::PI * 120.0 * 120.0 / 25.0;
        assert!((nf - want).abs() / want < 0.05, "{nf} vs {want}");
        let hosp = w.landmark("hospital").unwrap();
        let g = w.risk_grid();
        let c = g.cell_at(Point::new(hosp.x_m, hosp.y_m)).unwrap();
        assert!(g.is_no_fly(c));
        // Some towers above 60 m are obstacles, but most of the map is flyable.
        let obstacles = l.obstacle_count(&w.params);
        assert!(obstacles > 50, "{obstacles}");
        let no_fly = g.no_fly_count() as f64 / n;
        assert!(no_fly < 0.1, "{no_fly}");
        // Risk spreads over a range: streets riskier than building roofs.
        let mean = |lu: LandUse| {
            let v: Vec<f64> = (0..l.len())
                .filter(|&i| l.land_use[i] == lu && !g.is_no_fly_at(i))
                .map(|i| g.risk_at(i))
                .collect();
            v.iter().sum::<f64>() / v.len() as f64
        };
        assert!(mean(LandUse::Street) > 2.0 * mean(LandUse::Residential));
        assert!(mean(LandUse::Plaza) > mean(LandUse::Street));
    }

    #[test]
    fn size_is_configurable_and_bad_params_are_errors() {
        let p = CityParams {
            width_m: 600.0,
            height_m: 400.0,
            cell_size_m: 10.0,
            ..CityParams::default()
        };
        let g = builtin_city(&p).risk_grid();
        assert_eq!((g.width(), g.height()), (60, 40));
        let e = try_builtin_city(&CityParams {
            cell_size_m: -1.0,
            ..CityParams::default()
        })
        .unwrap_err();
        assert!(e.to_string().contains("cell_size_m"), "{e}");
        // Too many cells to build is refused before any layer is allocated.
        let e = try_builtin_city(&CityParams {
            width_m: 2000.0,
            height_m: 1500.0,
            cell_size_m: 0.05,
            ..CityParams::default()
        })
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "built-in city: field `width_m, height_m, cell_size_m`: 2000 x 1500 m in cells of 0.05 m \
             give 4e4 x 3e4 cells: from 1 x 1 to 134217728 cells in all (about 22 bytes each to build)"
        );
    }
}
