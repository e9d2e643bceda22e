//! Worlds from map files: a PLY point cloud or mesh (the format upstream's maps are stored in)
//! becomes a [`World`] that the simulator, the camera and the privileged baseline use like a
//! generated one.
//!
//! The map's points (and its faces, sampled densely) are rasterised into [`Voxels`] of
//! [`MapOptions::voxel`] metres and the occupied voxels become merged boxes, so the world's
//! signed distance and ray casts are exact for the voxelised map. Frames: the file's own
//! coordinates are taken as the world frame (right-handed, z up, metres), as upstream's maps
//! are. A point cloud needs voxels at least as large as its point spacing, or its surfaces
//! have holes.
//!
//! The voxel lattice is offset from the map's corner by a fraction of a voxel, so that no face
//! lies at a round height such as the protocol's 2 m flight height, where a level ray would only
//! graze it. A map world's [`World::params`] carry its bounds (the region the planners may fly
//! in: the map and the route, with [`MapOptions::margin`] around), ground and ceiling; its
//! `kind` and `seed` are only labels (the map is named by its file).

use super::ply::Ply;
use super::voxel::{VoxelError, Voxels};
use super::{Aabb, MazeKind, World, WorldParams};
use glam::Vec3;
use std::path::Path;

/// How a map file becomes a world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapOptions {
    /// Voxel edge (m).
    pub voxel: f32,
    /// Ground height (m), solid below; `None` when the map has its own ground (or none).
    pub ground: Option<f32>,
    /// Ceiling height (m), solid above; `None` for an open sky.
    pub ceiling: Option<f32>,
    /// Free space around the map and the route inside the world's bounds (m).
    pub margin: f32,
}

impl Default for MapOptions {
    /// 0.25 m voxels, ground at z = 0, open sky, 5 m margin.
    fn default() -> Self {
        Self {
            voxel: 0.25,
            ground: Some(0.0),
            ceiling: None,
            margin: 5.0,
        }
    }
}

/// Why a map cannot become a world.
#[derive(Clone, Debug, PartialEq)]
pub enum MapError {
    /// The file has no vertices.
    Empty,
    /// The voxel grid over the map cannot be made.
    Voxels(VoxelError),
    /// The ceiling is not above the ground.
    CeilingBelowGround {
        /// Ground height (m).
        ground: f32,
        /// Ceiling height (m).
        ceiling: f32,
    },
}

impl std::fmt::Display for MapError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            MapError::Empty => write!(f, "the map has no vertices"),
            MapError::Voxels(e) => write!(f, "voxelising the map: {e}"),
            MapError::CeilingBelowGround { ground, ceiling } => {
                write!(f, "ceiling {ceiling} m must be above the ground {ground} m")
            }
        }
    }
}

impl std::error::Error for MapError {}

/// The world of a parsed PLY map, with bounds that also hold the points of `route` (m, the
/// map's frame).
pub fn from_ply(ply: &Ply, options: &MapOptions, route: &[Vec3]) -> Result<World, MapError> {
    if ply.points.is_empty() {
        return Err(MapError::Empty);
    }
    if let (Some(ground), Some(ceiling)) = (options.ground, options.ceiling) {
        if ceiling.partial_cmp(&ground) != Some(std::cmp::Ordering::Greater) {
            return Err(MapError::CeilingBelowGround { ground, ceiling });
        }
    }
    let (lo, hi) = ply
        .points
        .iter()
        .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &p| {
            (lo.min(p), hi.max(p))
        });
    // 1.37 voxels of padding: faces at odd fractions of a voxel from the map's corner.
    let pad = Vec3::splat(options.voxel.abs() * 1.37);
    let region = Aabb::new(lo - pad, hi + pad);
    let mut voxels = Voxels::new(region, options.voxel).map_err(MapError::Voxels)?;
    voxels.fill_points(&ply.points);
    for face in &ply.faces {
        // Polygons as triangle fans; the loader checked every index.
        let corner = |i: u32| ply.points[i as usize];
        if let Some((&first, rest)) = face.split_first() {
            for pair in rest.windows(2) {
                voxels.fill_triangle([corner(first), corner(pair[0]), corner(pair[1])]);
            }
        }
    }
    let margin = if options.margin.is_finite() {
        options.margin.max(0.0)
    } else {
        0.0
    };
    let (flo, fhi) = route
        .iter()
        .filter(|p| p.is_finite())
        .fold((lo, hi), |(a, b), &p| (a.min(p), b.max(p)));
    let floor = options.ground.unwrap_or(flo.z - margin);
    let bounds = Aabb::new(
        (flo.truncate() - margin).extend(floor.min(flo.z)),
        (fhi.truncate() + margin).extend(fhi.z + margin),
    );
    let params = WorldParams {
        kind: MazeKind::Cave,
        seed: 0,
        density: 1.0,
        bounds,
        ground: options.ground,
        ceiling: options.ceiling,
        free_points: Vec::new(),
        clear_radius: 0.0,
        cell_size: 2.0,
    };
    Ok(World::from_primitives(params, voxels.boxes()))
}

/// [`from_ply`] of the PLY file at `path`.
pub fn load(path: &Path, options: &MapOptions, route: &[Vec3]) -> anyhow::Result<World> {
    let ply = super::ply::load(path)?;
    from_ply(&ply, options, route).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube_mesh(lo: Vec3, hi: Vec3) -> Ply {
        let points = (0..8)
            .map(|c| {
                Vec3::new(
                    if c & 1 == 0 { lo.x } else { hi.x },
                    if c & 2 == 0 { lo.y } else { hi.y },
                    if c & 4 == 0 { lo.z } else { hi.z },
                )
            })
            .collect();
        let faces = vec![
            vec![0, 1, 3, 2],
            vec![4, 5, 7, 6],
            vec![0, 1, 5, 4],
            vec![2, 3, 7, 6],
            vec![0, 2, 6, 4],
            vec![1, 3, 7, 5],
        ];
        Ply { points, faces }
    }

    #[test]
    fn a_mesh_becomes_a_solid_the_camera_sees() {
        let ply = cube_mesh(Vec3::new(4.0, -1.0, 0.0), Vec3::new(6.0, 1.0, 3.0));
        let opts = MapOptions {
            ground: None,
            ..MapOptions::default()
        };
        let start = Vec3::new(-2.0, 0.0, 1.5);
        let world = from_ply(&ply, &opts, &[start]).unwrap();
        // The faces' shell is solid: distance from in front of the cube is the gap to its face,
        // within a voxel; the bounds hold the route and the margin.
        let d = world.sdf(Vec3::new(2.0, 0.0, 1.5));
        assert!((d - 2.0).abs() <= opts.voxel * 1.5, "{d}");
        assert!(world.sdf(Vec3::new(4.05, 0.0, 1.5)) <= 0.0, "on the face");
        assert!(world.bounds().min.x <= start.x - 5.0 && world.bounds().max.x >= 11.0);
        // A ray straight ahead hits the face; with the default ground, the ground is there.
        let hit = world
            .raycast(Vec3::new(0.0, 0.0, 1.5), Vec3::X, 50.0)
            .unwrap();
        assert!((hit - 4.0).abs() <= opts.voxel * 1.5, "{hit}");
        let grounded = from_ply(&ply, &MapOptions::default(), &[]).unwrap();
        assert_eq!(grounded.sdf(Vec3::new(-3.0, 5.0, 1.0)), 1.0);
        // Without faces, the same corners alone are eight small solids.
        let corners = Ply {
            points: ply.points.clone(),
            faces: Vec::new(),
        };
        let w2 = from_ply(&corners, &opts, &[]).unwrap();
        assert_eq!(w2.primitives().len(), 8);
        assert!(w2.sdf(Vec3::new(5.0, 0.0, 1.5)) > 0.5);
    }

    #[test]
    fn bad_maps_are_refused() {
        assert_eq!(
            from_ply(&Ply::default(), &MapOptions::default(), &[]).unwrap_err(),
            MapError::Empty
        );
        let ply = cube_mesh(Vec3::ZERO, Vec3::ONE);
        let tiny = MapOptions {
            voxel: 1e-4,
            ..MapOptions::default()
        };
        let e = from_ply(&ply, &tiny, &[]).unwrap_err();
        assert!(e.to_string().contains("use larger voxels"), "{e}");
        let low = MapOptions {
            ceiling: Some(-1.0),
            ..MapOptions::default()
        };
        assert!(matches!(
            from_ply(&ply, &low, &[]),
            Err(MapError::CeilingBelowGround { .. })
        ));
    }
}
