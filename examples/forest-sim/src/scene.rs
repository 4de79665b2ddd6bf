//! Scenes: presets, generation, objects, materials and the acceleration structures.

use std::f64::consts::{PI, TAU};

use nalgebra::{
    Isometry2, Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector2, Vector3,
};
use parry3d::bounding_volume::Aabb;
use parry3d::math::Vector;
use parry3d::partitioning::{Bvh, BvhBuildStrategy};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::error::{
    ForestSimError, Result, check_non_negative, check_positive, check_range, check_unit, invalid,
};
use crate::geometry::{ObjectShape, Placed};
use crate::lidar::mix_seed;
use crate::raycast::Analytic;
use crate::terrain::Terrain;

/// The three environment groups of the paper (§IV-B): industrial, sparse and dense forest.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ScenePreset {
    /// Industrial yard: posts, barrels, guard rails, walls, containers, a few trees, flat ground.
    Indust,
    /// Sparse forest: few, small trees, open areas of chlorophyll-rich grass and bushes.
    Sparse,
    /// Dense forest: many trunks of varied diameter, logs, saplings, brambles, dense bushes.
    #[default]
    Dense,
}

impl ScenePreset {
    /// All presets, in a fixed order.
    pub const ALL: [ScenePreset; 3] = [Self::Indust, Self::Sparse, Self::Dense];

    /// The preset's lowercase name (`indust`, `sparse`, `dense`).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Indust => "indust",
            Self::Sparse => "sparse",
            Self::Dense => "dense",
        }
    }
}

impl std::str::FromStr for ScenePreset {
    type Err = ForestSimError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "indust" => Ok(Self::Indust),
            "sparse" => Ok(Self::Sparse),
            "dense" => Ok(Self::Dense),
            _ => Err(invalid(
                "scene.preset",
                s,
                "must be one of indust, sparse, dense",
            )),
        }
    }
}

/// Ground-truth traversability class.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Traversability {
    /// Non-traversable (label 0).
    NonTraversable,
    /// Traversable (label 1).
    Traversable,
}

impl Traversability {
    /// The `labels.csv` value: 1 TR, 0 NTR.
    pub fn label(&self) -> u8 {
        match self {
            Self::Traversable => 1,
            Self::NonTraversable => 0,
        }
    }
}

/// Surface materials; each has a reflectivity in the sensor's intensity table.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Material {
    /// Bare soil and leaf litter.
    Soil,
    /// Tree bark.
    Bark,
    /// Chlorophyll-rich grass blades.
    Grass,
    /// Leaves of bushes.
    Foliage,
    /// Chlorophyll-poor bramble canes and dry stems.
    Bramble,
    /// Bare wood (fallen logs, wooden posts).
    Wood,
    /// Concrete walls.
    Concrete,
    /// Bare metal (containers, guard rails).
    Metal,
    /// Painted metal (barrels, posts).
    Painted,
}

/// What an object is (drives its default label, material and whether it is a medium).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum ObjectKind {
    /// Standing tree trunk (rigid, NTR).
    Trunk,
    /// Fallen log (rigid, NTR).
    Log,
    /// Sapling stem (rigid surface; NTR above the stem-diameter threshold, else the robot bends it).
    Sapling,
    /// Grass patch (permeable medium, TR).
    Grass,
    /// Bush crown (permeable medium; NTR above the density threshold).
    Bush,
    /// Bramble thicket (permeable medium, TR).
    Bramble,
    /// Post or pylon (rigid, NTR).
    Post,
    /// Barrel (rigid, NTR).
    Barrel,
    /// Guard rail (rigid, NTR).
    GuardRail,
    /// Wall (rigid, NTR).
    Wall,
    /// Shipping container (rigid, NTR).
    Container,
    /// Hedge row: an elongated box of foliage (permeable medium; NTR above the bush density
    /// threshold, like a bush).
    Hedge,
}

impl ObjectKind {
    /// Lower-case name (`trunk`, `guard_rail`, …).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Trunk => "trunk",
            Self::Log => "log",
            Self::Sapling => "sapling",
            Self::Grass => "grass",
            Self::Bush => "bush",
            Self::Bramble => "bramble",
            Self::Post => "post",
            Self::Barrel => "barrel",
            Self::GuardRail => "guard_rail",
            Self::Wall => "wall",
            Self::Container => "container",
            Self::Hedge => "hedge",
        }
    }
}

/// One object of a scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneObject {
    /// What it is.
    pub kind: ObjectKind,
    /// Its geometry in the world.
    pub shape: ObjectShape,
    /// Material (intensity).
    pub material: Material,
    /// Ground-truth class of every voxel it occupies; NTR objects stop the robot.
    pub label: Traversability,
    /// `Some(k)`: a permeable medium with extinction `k` per metre (a ray's free path inside is
    /// exponential with mean `1/k`); `None`: an opaque surface.
    pub extinction: Option<f64>,
}

impl SceneObject {
    /// Whether the object stops the robot (every NTR object does).
    pub fn blocks_robot(&self) -> bool {
        self.label == Traversability::NonTraversable
    }
}

/// Terrain generation parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TerrainConfig {
    /// Heightfield grid spacing, metres.
    pub cell: f64,
    /// Amplitude of each undulation wave, metres.
    pub undulation_amplitude: f64,
    /// Wavelength range of the undulation waves, metres.
    pub undulation_wavelength: [f64; 2],
    /// Number of superposed undulation waves.
    pub undulation_waves: usize,
    /// Steep mounds (Gaussian bumps steeper than the robot can climb) per 100 m².
    pub mounds_per_100m2: f64,
    /// Mound height range, metres.
    pub mound_height: [f64; 2],
    /// Mound standard deviation range, metres (steepness ≈ 0.6·height/sigma).
    pub mound_sigma: [f64; 2],
    /// Steepest slope the robot climbs, degrees; steeper ground is NTR.
    pub max_traversable_slope_deg: f64,
    /// Small-scale roughness: standard deviation of a Gaussian height perturbation on a
    /// lattice of spacing `roughness_wavelength`, interpolated bilinearly to the terrain nodes
    /// (so a random point's perturbation has about 2/3 of this standard deviation), metres.
    /// 0 (the default) adds nothing. It is drawn from its own generator, so switching it on
    /// does not move the mounds or the objects.
    pub roughness_std: f64,
    /// Lattice spacing of the roughness, metres.
    pub roughness_wavelength: f64,
}

impl Default for TerrainConfig {
    fn default() -> Self {
        Self {
            cell: 0.2,
            undulation_amplitude: 0.15,
            undulation_wavelength: [6.0, 18.0],
            undulation_waves: 4,
            mounds_per_100m2: 0.3,
            mound_height: [0.8, 1.4],
            mound_sigma: [0.5, 0.9],
            max_traversable_slope_deg: 30.0,
            roughness_std: 0.0,
            roughness_wavelength: 0.6,
        }
    }
}

/// Object counts (per 100 m²) and size ranges.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PopulationConfig {
    /// Tree trunks per 100 m².
    pub trunks: f64,
    /// Trunk diameter range, metres.
    pub trunk_diameter: [f64; 2],
    /// Trunk height range, metres.
    pub trunk_height: [f64; 2],
    /// Fallen logs per 100 m².
    pub logs: f64,
    /// Log diameter range, metres.
    pub log_diameter: [f64; 2],
    /// Log length range, metres.
    pub log_length: [f64; 2],
    /// Saplings per 100 m².
    pub saplings: f64,
    /// Sapling stem diameter range, metres.
    pub sapling_diameter: [f64; 2],
    /// Sapling height range, metres.
    pub sapling_height: [f64; 2],
    /// Saplings with a stem at least this thick stop the robot (NTR), metres.
    pub sapling_ntr_diameter: f64,
    /// Grass patches per 100 m².
    pub grass_patches: f64,
    /// Grass patch radius range, metres.
    pub grass_radius: [f64; 2],
    /// Grass height range, metres.
    pub grass_height: [f64; 2],
    /// Bushes per 100 m².
    pub bushes: f64,
    /// Bush crown radius range, metres.
    pub bush_radius: [f64; 2],
    /// Bush foliage density range, in `[0, 1]` (extinction = density · `bush_max_extinction`).
    pub bush_density: [f64; 2],
    /// Bushes at least this dense stop the robot (NTR), in `[0, 1]`.
    pub bush_ntr_density: f64,
    /// Fraction of the bushes with a columnar crown (a vertical capsule, a young conifer or a
    /// fastigiate shrub) instead of a ball, in `[0, 1]` (default 0: all balls).
    pub bush_column_fraction: f64,
    /// Height-to-width ratio range of the columnar crowns.
    pub bush_column_aspect: [f64; 2],
    /// Bramble thickets per 100 m².
    pub brambles: f64,
    /// Bramble radius range, metres.
    pub bramble_radius: [f64; 2],
    /// Bramble height range, metres.
    pub bramble_height: [f64; 2],
    /// Posts (pylons, bollards) per 100 m².
    pub posts: f64,
    /// Barrels per 100 m².
    pub barrels: f64,
    /// Guard rails per 100 m².
    pub guard_rails: f64,
    /// Walls per 100 m².
    pub walls: f64,
    /// Shipping containers per 100 m².
    pub containers: f64,
    /// Hedge rows per 100 m² (default 0). A hedge is an oriented box of foliage with a density
    /// drawn from `bush_density` (NTR from `bush_ntr_density`, extinction = density ·
    /// `bush_max_extinction`); the robot starts clear of the NTR ones.
    pub hedges: f64,
    /// Hedge length range, metres.
    pub hedge_length: [f64; 2],
    /// Hedge width range, metres.
    pub hedge_width: [f64; 2],
    /// Hedge height range, metres.
    pub hedge_height: [f64; 2],
}

impl PopulationConfig {
    /// The population of a preset.
    pub fn preset(preset: ScenePreset) -> Self {
        let base = Self {
            trunks: 0.0,
            trunk_diameter: [0.08, 0.6],
            trunk_height: [4.0, 10.0],
            logs: 0.0,
            log_diameter: [0.15, 0.45],
            log_length: [1.5, 4.5],
            saplings: 0.0,
            sapling_diameter: [0.01, 0.08],
            sapling_height: [0.6, 2.5],
            sapling_ntr_diameter: 0.04,
            grass_patches: 0.0,
            grass_radius: [0.8, 2.5],
            grass_height: [0.15, 0.5],
            bushes: 0.0,
            bush_radius: [0.3, 0.9],
            bush_density: [0.15, 1.0],
            bush_ntr_density: 0.6,
            bush_column_fraction: 0.0,
            bush_column_aspect: [2.0, 3.5],
            brambles: 0.0,
            bramble_radius: [0.4, 1.2],
            bramble_height: [0.3, 0.8],
            posts: 0.0,
            barrels: 0.0,
            guard_rails: 0.0,
            walls: 0.0,
            containers: 0.0,
            hedges: 0.0,
            hedge_length: [2.0, 5.0],
            hedge_width: [0.6, 1.2],
            hedge_height: [0.8, 1.6],
        };
        match preset {
            ScenePreset::Indust => Self {
                trunks: 0.3,
                saplings: 0.5,
                grass_patches: 3.0,
                bushes: 1.0,
                posts: 2.5,
                barrels: 1.5,
                guard_rails: 0.4,
                walls: 0.3,
                containers: 0.12,
                ..base
            },
            ScenePreset::Sparse => Self {
                trunks: 1.2,
                trunk_diameter: [0.06, 0.3],
                trunk_height: [2.5, 6.0],
                logs: 0.3,
                saplings: 3.0,
                grass_patches: 5.0,
                grass_radius: [1.0, 3.0],
                bushes: 6.0,
                bush_density: [0.1, 0.8],
                brambles: 1.0,
                ..base
            },
            ScenePreset::Dense => Self {
                trunks: 5.0,
                logs: 1.0,
                saplings: 8.0,
                grass_patches: 2.0,
                bushes: 7.0,
                brambles: 4.0,
                ..base
            },
        }
    }
}

impl PopulationConfig {
    /// This population with the vegetation densities (grass, bushes, brambles, hedges) times
    /// `vegetation` and the rigid ones (trunks, logs, saplings, industrial objects) times
    /// `rigid`; sizes are kept.
    ///
    /// # Examples
    /// ```
    /// use forest_sim::{PopulationConfig, ScenePreset};
    /// let p = PopulationConfig::preset(ScenePreset::Dense).scaled(2.0, 0.5);
    /// assert_eq!(p.bushes, 14.0);
    /// assert_eq!(p.trunks, 2.5);
    /// ```
    pub fn scaled(&self, vegetation: f64, rigid: f64) -> Self {
        Self {
            grass_patches: self.grass_patches * vegetation,
            bushes: self.bushes * vegetation,
            brambles: self.brambles * vegetation,
            hedges: self.hedges * vegetation,
            trunks: self.trunks * rigid,
            logs: self.logs * rigid,
            saplings: self.saplings * rigid,
            posts: self.posts * rigid,
            barrels: self.barrels * rigid,
            guard_rails: self.guard_rails * rigid,
            walls: self.walls * rigid,
            containers: self.containers * rigid,
            ..self.clone()
        }
    }
}

impl Default for PopulationConfig {
    fn default() -> Self {
        Self::preset(ScenePreset::default())
    }
}

/// Extinction coefficients of the permeable media, per metre.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MediaConfig {
    /// Grass, per metre.
    pub grass_extinction: f64,
    /// A bush of density 1, per metre (a bush's extinction is its density times this).
    pub bush_max_extinction: f64,
    /// Brambles, per metre.
    pub bramble_extinction: f64,
}

impl Default for MediaConfig {
    fn default() -> Self {
        Self {
            grass_extinction: 6.0,
            bush_max_extinction: 10.0,
            bramble_extinction: 3.0,
        }
    }
}

/// Dimensions of the industrial objects (fixed catalogue sizes).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IndustConfig {
    /// Post diameter range, metres.
    pub post_diameter: [f64; 2],
    /// Post height range, metres.
    pub post_height: [f64; 2],
    /// Barrel diameter and height, metres (a 200 l drum).
    pub barrel_size: [f64; 2],
    /// Guard rail length range, metres.
    pub rail_length: [f64; 2],
    /// Guard rail height above ground and beam radius, metres.
    pub rail_height_radius: [f64; 2],
    /// Wall length range, metres.
    pub wall_length: [f64; 2],
    /// Wall height range, metres.
    pub wall_height: [f64; 2],
    /// Wall thickness, metres.
    pub wall_thickness: f64,
    /// Container length, width, height (its extent along its own x, y, z), metres (a 20 ft ISO
    /// container; written `[length, width, height]` in a config file).
    pub container_size: Vector3<f64>,
}

impl Default for IndustConfig {
    fn default() -> Self {
        Self {
            post_diameter: [0.08, 0.2],
            post_height: [1.0, 2.0],
            barrel_size: [0.58, 0.88],
            rail_length: [2.0, 6.0],
            rail_height_radius: [0.6, 0.06],
            wall_length: [2.0, 6.0],
            wall_height: [1.0, 2.5],
            wall_thickness: 0.2,
            container_size: Vector3::new(6.06, 2.44, 2.59),
        }
    }
}

/// Everything that defines a generated scene; the same config always gives the same scene.
///
/// # Examples
/// ```
/// use forest_sim::{Scene, SceneConfig, ScenePreset, na::Vector2};
/// let mut config = SceneConfig::preset(ScenePreset::Sparse, 7);
/// config.size = Vector2::new(12.0, 12.0);
/// let scene = Scene::generate(&config).unwrap();
/// assert!(!scene.objects().is_empty());
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(from = "SceneConfigToml")]
pub struct SceneConfig {
    /// The environment group (sets `population` when built with [`SceneConfig::preset`]).
    pub preset: ScenePreset,
    /// Random seed of the scene.
    pub seed: u64,
    /// Extent along x and y, metres; the scene covers `[0, size.x] × [0, size.y]` (written
    /// `[x, y]` in a config file).
    pub size: Vector2<f64>,
    /// Radius around the robot start kept free of obstacles and mounds, metres.
    pub start_clearance: f64,
    /// Largest fraction of the area the rigid objects' footprints may cover.
    pub max_rigid_cover: f64,
    /// Placement attempts per requested object before giving up.
    pub placement_attempts: usize,
    /// Terrain generation.
    pub terrain: TerrainConfig,
    /// Object counts and sizes.
    pub population: PopulationConfig,
    /// Media extinction.
    pub media: MediaConfig,
    /// Industrial object dimensions.
    pub indust: IndustConfig,
}

/// [`SceneConfig`] as read from TOML: every field optional, missing ones taken from the
/// preset (so `preset = "sparse"` alone gives the sparse population).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneConfigToml {
    preset: Option<ScenePreset>,
    seed: Option<u64>,
    size: Option<Vector2<f64>>,
    start_clearance: Option<f64>,
    max_rigid_cover: Option<f64>,
    placement_attempts: Option<usize>,
    terrain: Option<TerrainConfig>,
    population: Option<PopulationConfig>,
    media: Option<MediaConfig>,
    indust: Option<IndustConfig>,
}

impl From<SceneConfigToml> for SceneConfig {
    fn from(t: SceneConfigToml) -> Self {
        let base = SceneConfig::preset(t.preset.unwrap_or_default(), t.seed.unwrap_or(0));
        Self {
            size: t.size.unwrap_or(base.size),
            start_clearance: t.start_clearance.unwrap_or(base.start_clearance),
            max_rigid_cover: t.max_rigid_cover.unwrap_or(base.max_rigid_cover),
            placement_attempts: t.placement_attempts.unwrap_or(base.placement_attempts),
            terrain: t.terrain.unwrap_or(base.terrain.clone()),
            population: t.population.unwrap_or(base.population.clone()),
            media: t.media.unwrap_or(base.media.clone()),
            indust: t.indust.unwrap_or(base.indust.clone()),
            ..base
        }
    }
}

impl SceneConfig {
    /// The config of a preset with a seed, 30 × 30 m.
    pub fn preset(preset: ScenePreset, seed: u64) -> Self {
        let mut terrain = TerrainConfig::default();
        if preset == ScenePreset::Indust {
            // A yard: flatter ground, fewer mounds (embankments).
            terrain.undulation_amplitude = 0.05;
            terrain.mounds_per_100m2 = 0.1;
        }
        Self {
            preset,
            seed,
            size: Vector2::new(30.0, 30.0),
            start_clearance: 2.5,
            max_rigid_cover: 0.5,
            placement_attempts: 60,
            terrain,
            population: PopulationConfig::preset(preset),
            media: MediaConfig::default(),
            indust: IndustConfig::default(),
        }
    }

    /// The robot's start position (the scene centre), world frame, metres.
    pub fn start_xy(&self) -> Point2<f64> {
        Point2::new(0.5 * self.size.x, 0.5 * self.size.y)
    }

    /// Check every field.
    ///
    /// # Errors
    /// [`ForestSimError::InvalidConfig`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        check_positive("scene.size[0]", self.size.x)?;
        check_positive("scene.size[1]", self.size.y)?;
        check_non_negative("scene.start_clearance", self.start_clearance)?;
        check_unit("scene.max_rigid_cover", self.max_rigid_cover)?;
        let t = &self.terrain;
        check_positive("terrain.cell", t.cell)?;
        check_non_negative("terrain.undulation_amplitude", t.undulation_amplitude)?;
        check_range(
            "terrain.undulation_wavelength",
            t.undulation_wavelength,
            1e-3,
        )?;
        check_non_negative("terrain.mounds_per_100m2", t.mounds_per_100m2)?;
        check_range("terrain.mound_height", t.mound_height, 0.0)?;
        check_range("terrain.mound_sigma", t.mound_sigma, 1e-3)?;
        check_non_negative("terrain.roughness_std", t.roughness_std)?;
        check_positive("terrain.roughness_wavelength", t.roughness_wavelength)?;
        if !(t.max_traversable_slope_deg > 0.0 && t.max_traversable_slope_deg < 90.0) {
            return Err(invalid(
                "terrain.max_traversable_slope_deg",
                t.max_traversable_slope_deg,
                "must be in (0, 90)",
            ));
        }
        if self.size.x < 2.0 * t.cell || self.size.y < 2.0 * t.cell {
            return Err(invalid(
                "scene.size",
                self.size.as_slice(),
                format!("must span at least two terrain cells ({} m)", 2.0 * t.cell),
            ));
        }
        let p = &self.population;
        for (field, v) in [
            ("population.trunks", p.trunks),
            ("population.logs", p.logs),
            ("population.saplings", p.saplings),
            ("population.grass_patches", p.grass_patches),
            ("population.bushes", p.bushes),
            ("population.brambles", p.brambles),
            ("population.posts", p.posts),
            ("population.barrels", p.barrels),
            ("population.guard_rails", p.guard_rails),
            ("population.walls", p.walls),
            ("population.containers", p.containers),
            ("population.hedges", p.hedges),
        ] {
            check_non_negative(field, v)?;
        }
        for (field, r) in [
            ("population.trunk_diameter", p.trunk_diameter),
            ("population.trunk_height", p.trunk_height),
            ("population.log_diameter", p.log_diameter),
            ("population.log_length", p.log_length),
            ("population.sapling_diameter", p.sapling_diameter),
            ("population.sapling_height", p.sapling_height),
            ("population.grass_radius", p.grass_radius),
            ("population.grass_height", p.grass_height),
            ("population.bush_radius", p.bush_radius),
            ("population.bramble_radius", p.bramble_radius),
            ("population.bramble_height", p.bramble_height),
            ("population.bush_column_aspect", p.bush_column_aspect),
            ("population.hedge_length", p.hedge_length),
            ("population.hedge_width", p.hedge_width),
            ("population.hedge_height", p.hedge_height),
            ("indust.post_diameter", self.indust.post_diameter),
            ("indust.post_height", self.indust.post_height),
            ("indust.rail_length", self.indust.rail_length),
            ("indust.wall_length", self.indust.wall_length),
            ("indust.wall_height", self.indust.wall_height),
        ] {
            check_range(field, r, 1e-3)?;
        }
        check_range("population.bush_density", p.bush_density, 0.0)?;
        check_unit("population.bush_density[1]", p.bush_density[1])?;
        check_unit("population.bush_ntr_density", p.bush_ntr_density)?;
        check_unit("population.bush_column_fraction", p.bush_column_fraction)?;
        check_positive("population.sapling_ntr_diameter", p.sapling_ntr_diameter)?;
        check_positive("indust.barrel_size[0]", self.indust.barrel_size[0])?;
        check_positive("indust.barrel_size[1]", self.indust.barrel_size[1])?;
        check_positive(
            "indust.rail_height_radius[0]",
            self.indust.rail_height_radius[0],
        )?;
        check_positive(
            "indust.rail_height_radius[1]",
            self.indust.rail_height_radius[1],
        )?;
        check_positive("indust.wall_thickness", self.indust.wall_thickness)?;
        for (i, v) in self.indust.container_size.iter().enumerate() {
            check_positive(
                [
                    "indust.container_size[0]",
                    "indust.container_size[1]",
                    "indust.container_size[2]",
                ][i],
                *v,
            )?;
        }
        let m = &self.media;
        check_positive("media.grass_extinction", m.grass_extinction)?;
        check_positive("media.bush_max_extinction", m.bush_max_extinction)?;
        check_positive("media.bramble_extinction", m.bramble_extinction)?;
        // The expected footprint of the rigid objects must leave room to drive.
        let mean = |r: [f64; 2]| 0.5 * (r[0] + r[1]);
        let disc = |d: f64| PI * 0.25 * d * d;
        let i = &self.indust;
        let per_m2 = (p.trunks * disc(mean(p.trunk_diameter))
            + p.logs * mean(p.log_length) * mean(p.log_diameter)
            + p.saplings * disc(mean(p.sapling_diameter))
            + p.posts * disc(mean(i.post_diameter))
            + p.barrels * disc(i.barrel_size[0])
            + p.guard_rails * mean(i.rail_length) * 2.0 * i.rail_height_radius[1]
            + p.walls * mean(i.wall_length) * i.wall_thickness
            + p.containers * i.container_size.x * i.container_size.y)
            / 100.0;
        if per_m2 > self.max_rigid_cover {
            return Err(invalid(
                "population",
                per_m2,
                "rigid objects would cover more of the area than max_rigid_cover",
            ));
        }
        Ok(())
    }
}

impl Default for SceneConfig {
    fn default() -> Self {
        Self::preset(ScenePreset::default(), 0)
    }
}

/// A scene: terrain, objects and the BVHs for ray casts and collision queries.
///
/// # Frames
/// World frame, metres, z up; the scene covers `[0, size_x] × [0, size_y]` for generated
/// scenes, or the terrain's bounds for [`Scene::from_parts`].
#[derive(Clone)]
pub struct Scene {
    terrain: Terrain,
    objects: Vec<SceneObject>,
    pub(crate) placed: Vec<Placed>,
    /// Closed-form ray casts per object.
    pub(crate) analytic: Vec<Analytic>,
    /// Everything that can reflect lies in this box: `[min xyz, max xyz]`.
    pub(crate) world_box: [f64; 6],
    /// Lowest and highest z of any medium (rays outside this slab skip the media).
    pub(crate) media_z: [f64; 2],
    /// Media ids per cell of a 2D grid over the world box (rays collect candidates by a
    /// 2D march instead of a BVH traversal, ~2x cheaper here).
    pub(crate) media_grid: MediaGrid,
    pub(crate) solid_ids: Vec<usize>,
    pub(crate) solid_bvh: Bvh,
    pub(crate) media_ids: Vec<usize>,
    pub(crate) blocker_ids: Vec<usize>,
    pub(crate) blocker_bvh: Bvh,
    start: Isometry2<f64>,
}

impl std::fmt::Debug for Scene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scene")
            .field("bounds", &self.terrain.bounds())
            .field("objects", &self.objects.len())
            .field("start", &self.start)
            .finish()
    }
}

/// Cell size of the media grid, metres.
const MEDIA_CELL: f64 = 1.0;

/// A 2D grid over the xy extent of the world box listing the media whose AABB overlaps
/// each cell.
#[derive(Clone, Debug)]
pub(crate) struct MediaGrid {
    pub(crate) origin: [f64; 2],
    pub(crate) cell: f64,
    pub(crate) nx: usize,
    pub(crate) ny: usize,
    /// Start of each cell's list in `ids` (`nx·ny + 1` offsets).
    pub(crate) offsets: Vec<u32>,
    pub(crate) ids: Vec<u32>,
}

impl MediaGrid {
    fn new(world_box: &[f64; 6], placed: &[Placed], media_ids: &[usize]) -> Self {
        let origin = [world_box[0], world_box[1]];
        let nx = ((world_box[3] - world_box[0]) / MEDIA_CELL).ceil().max(1.0) as usize;
        let ny = ((world_box[4] - world_box[1]) / MEDIA_CELL).ceil().max(1.0) as usize;
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); nx * ny];
        let index = |v: f64, o: f64, n: usize| {
            (((v - o) / MEDIA_CELL).floor().max(0.0) as usize).min(n - 1)
        };
        for &id in media_ids {
            let aabb = placed[id].aabb();
            let (i0, i1) = (
                index(aabb.mins.x as f64, origin[0], nx),
                index(aabb.maxs.x as f64, origin[0], nx),
            );
            let (j0, j1) = (
                index(aabb.mins.y as f64, origin[1], ny),
                index(aabb.maxs.y as f64, origin[1], ny),
            );
            for j in j0..=j1 {
                for i in i0..=i1 {
                    lists[j * nx + i].push(id as u32);
                }
            }
        }
        let mut offsets = Vec::with_capacity(nx * ny + 1);
        let mut ids = Vec::new();
        offsets.push(0);
        for list in lists {
            ids.extend(list);
            offsets.push(ids.len() as u32);
        }
        Self {
            origin,
            cell: MEDIA_CELL,
            nx,
            ny,
            offsets,
            ids,
        }
    }

    /// The media listed in cell `(i, j)`.
    #[inline]
    pub(crate) fn cell(&self, i: usize, j: usize) -> &[u32] {
        let c = j * self.nx + i;
        &self.ids[self.offsets[c] as usize..self.offsets[c + 1] as usize]
    }
}

/// Margin around the scene's content for the ray clipping box, metres.
const WORLD_BOX_MARGIN: f64 = 0.5;

fn build_bvh(placed: &[Placed], ids: &[usize]) -> Bvh {
    let aabbs: Vec<Aabb> = ids.iter().map(|&i| placed[i].aabb()).collect();
    Bvh::from_leaves(BvhBuildStrategy::Binned, &aabbs)
}

impl Scene {
    /// Generate the scene of `config`.
    ///
    /// # Errors
    /// [`ForestSimError::InvalidConfig`] for a bad config, [`ForestSimError::Placement`] when
    /// the requested densities do not fit.
    pub fn generate(config: &SceneConfig) -> Result<Self> {
        config.validate()?;
        let mut generator = Generator::new(config);
        let terrain = generator.terrain()?;
        let objects = generator.objects(&terrain)?;
        let start = Isometry2::new(config.start_xy().coords, 0.0);
        Self::from_parts(terrain, objects, start)
    }

    /// A scene from explicit parts (custom scenes, tests). `start` = the robot's start pose on
    /// the ground plane (position x, y and heading yaw).
    ///
    /// # Frames
    /// `start`: base_link's planar pose in the world frame (metres, radians).
    ///
    /// # Errors
    /// [`ForestSimError::InvalidConfig`] for an object with non-finite or non-positive
    /// dimensions or a negative extinction.
    ///
    /// # Examples
    /// ```
    /// use forest_sim::{Scene, Terrain};
    /// use forest_sim::na::{Isometry2, Point2, Vector2};
    /// let terrain = Terrain::flat(Point2::new(-5.0, -5.0), Point2::new(5.0, 5.0), 0.0, 0.5, 0.5)?;
    /// let scene = Scene::from_parts(terrain, vec![], Isometry2::new(Vector2::new(1.0, 2.0), 0.5))?;
    /// assert_eq!(scene.start().translation.vector, Vector2::new(1.0, 2.0));
    /// assert!((scene.start().rotation.angle() - 0.5).abs() < 1e-12);
    /// assert_eq!(scene.bounds(), (Point2::new(-5.0, -5.0), Point2::new(5.0, 5.0)));
    /// # Ok::<(), forest_sim::ForestSimError>(())
    /// ```
    pub fn from_parts(
        terrain: Terrain,
        objects: Vec<SceneObject>,
        start: Isometry2<f64>,
    ) -> Result<Self> {
        for object in &objects {
            if !object.shape.is_valid() {
                return Err(invalid(
                    "object.shape",
                    &object.shape,
                    "dimensions must be finite and > 0",
                ));
            }
            if let Some(k) = object.extinction {
                check_positive("object.extinction", k)?;
            }
        }
        let placed: Vec<Placed> = objects.iter().map(|o| o.shape.placed()).collect();
        let analytic = objects.iter().map(|o| Analytic::new(&o.shape)).collect();
        let (min, max) = terrain.bounds();
        let mut world_box = [
            min.x,
            min.y,
            terrain.min_height(),
            max.x,
            max.y,
            terrain.max_height(),
        ];
        for p in &placed {
            let aabb = p.aabb();
            for k in 0..3 {
                world_box[k] = world_box[k].min(aabb.mins[k] as f64);
                world_box[k + 3] = world_box[k + 3].max(aabb.maxs[k] as f64);
            }
        }
        for k in 0..3 {
            world_box[k] -= WORLD_BOX_MARGIN;
            world_box[k + 3] += WORLD_BOX_MARGIN;
        }
        let solid_ids: Vec<usize> = (0..objects.len())
            .filter(|&i| objects[i].extinction.is_none())
            .collect();
        let media_ids: Vec<usize> = (0..objects.len())
            .filter(|&i| objects[i].extinction.is_some())
            .collect();
        let mut media_z = [f64::INFINITY, f64::NEG_INFINITY];
        for &id in &media_ids {
            let aabb = placed[id].aabb();
            media_z[0] = media_z[0].min(aabb.mins.z as f64);
            media_z[1] = media_z[1].max(aabb.maxs.z as f64);
        }
        let media_grid = MediaGrid::new(&world_box, &placed, &media_ids);
        let blocker_ids: Vec<usize> = (0..objects.len())
            .filter(|&i| objects[i].blocks_robot())
            .collect();
        Ok(Self {
            solid_bvh: build_bvh(&placed, &solid_ids),
            blocker_bvh: build_bvh(&placed, &blocker_ids),
            terrain,
            objects,
            placed,
            analytic,
            world_box,
            media_z,
            media_grid,
            solid_ids,
            media_ids,
            blocker_ids,
            start,
        })
    }

    /// The ground.
    pub fn terrain(&self) -> &Terrain {
        &self.terrain
    }

    /// All objects, in generation order (indices are object ids).
    pub fn objects(&self) -> &[SceneObject] {
        &self.objects
    }

    /// The minimum and maximum corners `(min, max)` of the ground rectangle, world frame,
    /// metres.
    pub fn bounds(&self) -> (Point2<f64>, Point2<f64>) {
        self.terrain.bounds()
    }

    /// The robot's start pose on the ground plane (world frame, metres, radians).
    pub fn start(&self) -> Isometry2<f64> {
        self.start
    }

    /// The world-frame bounding box `(min, max)` of object `id` (an index into
    /// [`objects`](Self::objects)), or `None` for an id out of range.
    pub fn object_bounds(&self, id: usize) -> Option<(Point3<f64>, Point3<f64>)> {
        let aabb = self.placed.get(id)?.aabb();
        let p = |v: Vector| Point3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2]));
        Some((p(aabb.mins), p(aabb.maxs)))
    }

    /// Whether the shape of object `id` intersects the oriented box `half_extents` centred at
    /// `pose` (world frame; `false` for an id out of range): what
    /// [`blockers_intersecting_box`](Self::blockers_intersecting_box) tests, for any object,
    /// vegetation included.
    pub fn object_intersects_box(
        &self,
        id: usize,
        pose: &Isometry3<f64>,
        half_extents: &Vector3<f64>,
    ) -> bool {
        let Some(placed) = self.placed.get(id) else {
            return false;
        };
        let half = Vector::new(
            half_extents.x as f32,
            half_extents.y as f32,
            half_extents.z as f32,
        );
        placed.intersects_cuboid(&crate::geometry::to_pose(pose), half)
    }

    /// Ids of the objects that stop the robot whose shape intersects the oriented box
    /// `half_extents` centred at `pose`.
    ///
    /// # Frames
    /// `pose`: box centre in the world frame.
    pub fn blockers_intersecting_box(
        &self,
        pose: &Isometry3<f64>,
        half_extents: &Vector3<f64>,
    ) -> Vec<usize> {
        let parry_pose = crate::geometry::to_pose(pose);
        let half = Vector::new(
            half_extents.x as f32,
            half_extents.y as f32,
            half_extents.z as f32,
        );
        let cuboid = parry3d::shape::Cuboid::new(half);
        let aabb = parry3d::shape::Shape::compute_aabb(&cuboid, &parry_pose);
        let mut hits: Vec<usize> = self
            .blocker_bvh
            .intersect_aabb(&aabb)
            .map(|leaf| self.blocker_ids[leaf as usize])
            .filter(|&id| self.placed[id].intersects_cuboid(&parry_pose, half))
            .collect();
        hits.sort_unstable();
        hits
    }
}

/// Deterministic scene generator.
struct Generator<'a> {
    config: &'a SceneConfig,
    rng: ChaCha8Rng,
    /// Footprints `(x, y, radius)` of the rigid objects placed so far.
    footprints: Vec<(f64, f64, f64)>,
}

fn uniform(rng: &mut ChaCha8Rng, r: [f64; 2]) -> f64 {
    if r[1] > r[0] {
        rng.random_range(r[0]..r[1])
    } else {
        r[0]
    }
}

/// Depth objects are sunk into the ground so they stand flush on slopes, metres.
const SINK: f64 = 0.1;

/// Salt of the roughness generator's seed (its own stream: the rest of the scene is the same
/// with or without roughness).
const ROUGHNESS_SALT: u64 = 0x0006_F0F6_4E55;

/// Add the lattice roughness of `t` to the `nx × ny` node heights (spacing `t.cell`).
fn add_roughness(heights: &mut [f64], nx: usize, ny: usize, c: &SceneConfig, t: &TerrainConfig) {
    let w = t.roughness_wavelength;
    let lx = (c.size.x / w).ceil() as usize + 2;
    let ly = (c.size.y / w).ceil() as usize + 2;
    let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(c.seed ^ ROUGHNESS_SALT));
    let lattice: Vec<f64> = (0..lx * ly)
        .map(|_| {
            let n: f64 = StandardNormal.sample(&mut rng);
            t.roughness_std * n
        })
        .collect();
    for j in 0..ny {
        for i in 0..nx {
            let fx = i as f64 * t.cell / w;
            let fy = j as f64 * t.cell / w;
            let (a, b) = (
                (fx.floor() as usize).min(lx - 2),
                (fy.floor() as usize).min(ly - 2),
            );
            let (u, v) = (fx - a as f64, fy - b as f64);
            let at = |p: usize, q: usize| lattice[q * lx + p];
            heights[j * nx + i] += (1.0 - u) * (1.0 - v) * at(a, b)
                + u * (1.0 - v) * at(a + 1, b)
                + (1.0 - u) * v * at(a, b + 1)
                + u * v * at(a + 1, b + 1);
        }
    }
}

impl<'a> Generator<'a> {
    fn new(config: &'a SceneConfig) -> Self {
        Self {
            config,
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            footprints: Vec::new(),
        }
    }

    fn area_100m2(&self) -> f64 {
        self.config.size.x * self.config.size.y / 100.0
    }

    fn count(&mut self, per_100m2: f64) -> usize {
        // Round stochastically so fractional expected counts are honoured on average.
        let expected = per_100m2 * self.area_100m2();
        let base = expected.floor();
        let extra = usize::from(self.rng.random_bool((expected - base).clamp(0.0, 1.0)));
        base as usize + extra
    }

    fn terrain(&mut self) -> Result<Terrain> {
        let c = self.config;
        let t = &c.terrain;
        let nx = (c.size.x / t.cell).ceil() as usize + 1;
        let ny = (c.size.y / t.cell).ceil() as usize + 1;
        let waves: Vec<(f64, f64, f64, f64)> = (0..t.undulation_waves)
            .map(|_| {
                let wavelength = uniform(&mut self.rng, t.undulation_wavelength);
                let dir = self.rng.random_range(0.0..TAU);
                let phase = self.rng.random_range(0.0..TAU);
                (TAU / wavelength, dir.cos(), dir.sin(), phase)
            })
            .collect();
        let start = c.start_xy();
        let n_mounds = self.count(t.mounds_per_100m2);
        let mut mounds = Vec::with_capacity(n_mounds);
        for _ in 0..n_mounds * c.placement_attempts.max(1) {
            if mounds.len() == n_mounds {
                break;
            }
            let x = self.rng.random_range(0.0..c.size.x);
            let y = self.rng.random_range(0.0..c.size.y);
            let h = uniform(&mut self.rng, t.mound_height);
            let s = uniform(&mut self.rng, t.mound_sigma);
            if (x - start.x).hypot(y - start.y) > c.start_clearance + 3.0 * s {
                mounds.push((x, y, h, s));
            }
        }
        let mut heights = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                let x = i as f64 * t.cell;
                let y = j as f64 * t.cell;
                let mut h = 0.0;
                for &(k, dx, dy, phase) in &waves {
                    h += t.undulation_amplitude * (k * (dx * x + dy * y) + phase).sin();
                }
                for &(mx, my, mh, ms) in &mounds {
                    let d2 = (x - mx).powi(2) + (y - my).powi(2);
                    h += mh * (-0.5 * d2 / (ms * ms)).exp();
                }
                heights.push(h);
            }
        }
        if t.roughness_std > 0.0 {
            add_roughness(&mut heights, nx, ny, c, t);
        }
        Terrain::from_heights(
            Point2::origin(),
            t.cell,
            nx,
            ny,
            heights,
            t.max_traversable_slope_deg.to_radians(),
        )
    }

    /// A free footprint of radius `r` (rigid objects do not overlap, keep the start clear).
    fn free_spot(&mut self, r: f64, clear_start: bool) -> Option<(f64, f64)> {
        let c = self.config;
        let start = c.start_xy();
        for _ in 0..c.placement_attempts.max(1) {
            let x = self.rng.random_range(0.0..c.size.x);
            let y = self.rng.random_range(0.0..c.size.y);
            if clear_start && (x - start.x).hypot(y - start.y) < c.start_clearance + r {
                continue;
            }
            if self
                .footprints
                .iter()
                .all(|&(fx, fy, fr)| (x - fx).hypot(y - fy) > r + fr)
            {
                return Some((x, y));
            }
        }
        None
    }

    /// Place `n` rigid objects built by `make(rng, x, y) -> (object(s), footprint radius)`.
    fn place_rigid(
        &mut self,
        kind: &'static str,
        n: usize,
        terrain: &Terrain,
        out: &mut Vec<SceneObject>,
        mut make: impl FnMut(&mut ChaCha8Rng, &Terrain, f64, f64) -> (Vec<SceneObject>, f64),
        radius: impl Fn(&mut ChaCha8Rng) -> f64,
    ) -> Result<()> {
        for placed in 0..n {
            let r = radius(&mut self.rng);
            let Some((x, y)) = self.free_spot(r, true) else {
                return Err(ForestSimError::Placement {
                    kind,
                    requested: n,
                    placed,
                });
            };
            let (objects, footprint) = make(&mut self.rng, terrain, x, y);
            self.footprints.push((x, y, footprint.max(r)));
            out.extend(objects);
        }
        Ok(())
    }

    fn objects(&mut self, terrain: &Terrain) -> Result<Vec<SceneObject>> {
        let c = self.config;
        let p = c.population.clone();
        let ind = c.indust.clone();
        let media = c.media.clone();
        let mut out = Vec::new();
        let ground = |t: &Terrain, x: f64, y: f64| Point3::new(x, y, t.height(x, y) - SINK);
        let rigid = |kind, shape, material| SceneObject {
            kind,
            shape,
            material,
            label: Traversability::NonTraversable,
            extinction: None,
        };

        // Industrial structures first: they are the largest footprints.
        let n = self.count(p.containers);
        let cs = ind.container_size;
        self.place_rigid(
            "container",
            n,
            terrain,
            &mut out,
            |rng, t, x, y| {
                let yaw = rng.random_range(0.0..PI);
                let z = t.height(x, y) - SINK + 0.5 * cs.z;
                let pose = Isometry3::from_parts(
                    Translation3::new(x, y, z),
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
                );
                let shape = ObjectShape::Box {
                    pose,
                    half_extents: Vector3::new(0.5 * cs.x, 0.5 * cs.y, 0.5 * cs.z + SINK),
                };
                (
                    vec![rigid(ObjectKind::Container, shape, Material::Metal)],
                    0.5 * cs.x.hypot(cs.y),
                )
            },
            |_| 0.5 * cs.x.hypot(cs.y),
        )?;
        let n = self.count(p.walls);
        self.place_rigid(
            "wall",
            n,
            terrain,
            &mut out,
            |rng, t, x, y| {
                let len = uniform(rng, ind.wall_length);
                let h = uniform(rng, ind.wall_height);
                let yaw = rng.random_range(0.0..PI);
                let z = t.height(x, y) - SINK + 0.5 * h;
                let pose = Isometry3::from_parts(
                    Translation3::new(x, y, z),
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
                );
                let shape = ObjectShape::Box {
                    pose,
                    half_extents: Vector3::new(0.5 * len, 0.5 * ind.wall_thickness, 0.5 * h + SINK),
                };
                (
                    vec![rigid(ObjectKind::Wall, shape, Material::Concrete)],
                    0.5 * len,
                )
            },
            |_| 0.5 * ind.wall_length[1],
        )?;
        let n = self.count(p.guard_rails);
        let [rail_h, rail_r] = ind.rail_height_radius;
        self.place_rigid(
            "guard rail",
            n,
            terrain,
            &mut out,
            |rng, t, x, y| {
                let len = uniform(rng, ind.rail_length);
                let yaw = rng.random_range(0.0..PI);
                let d = Vector3::new(yaw.cos(), yaw.sin(), 0.0) * (0.5 * len);
                let (ax, ay) = (x - d.x, y - d.y);
                let (bx, by) = (x + d.x, y + d.y);
                let a = Point3::new(ax, ay, t.height(ax, ay) + rail_h);
                let b = Point3::new(bx, by, t.height(bx, by) + rail_h);
                let post = |g: Point3<f64>, top: Point3<f64>| ObjectShape::Cylinder {
                    base: g,
                    top,
                    radius: rail_r,
                };
                let objects = vec![
                    rigid(
                        ObjectKind::GuardRail,
                        ObjectShape::Capsule {
                            a,
                            b,
                            radius: rail_r,
                        },
                        Material::Metal,
                    ),
                    rigid(
                        ObjectKind::GuardRail,
                        post(ground(t, ax, ay), a),
                        Material::Metal,
                    ),
                    rigid(
                        ObjectKind::GuardRail,
                        post(ground(t, bx, by), b),
                        Material::Metal,
                    ),
                ];
                (objects, 0.5 * len)
            },
            |_| 0.5 * ind.rail_length[1],
        )?;
        let n = self.count(p.barrels);
        let [barrel_d, barrel_h] = ind.barrel_size;
        self.place_rigid(
            "barrel",
            n,
            terrain,
            &mut out,
            |_, t, x, y| {
                let shape =
                    ObjectShape::upright_cylinder(ground(t, x, y), 0.5 * barrel_d, barrel_h + SINK);
                (
                    vec![rigid(ObjectKind::Barrel, shape, Material::Painted)],
                    0.5 * barrel_d,
                )
            },
            |_| 0.5 * barrel_d,
        )?;
        let n = self.count(p.posts);
        self.place_rigid(
            "post",
            n,
            terrain,
            &mut out,
            |rng, t, x, y| {
                let d = uniform(rng, ind.post_diameter);
                let h = uniform(rng, ind.post_height);
                let material = if rng.random_bool(0.5) {
                    Material::Painted
                } else {
                    Material::Wood
                };
                let shape = ObjectShape::upright_cylinder(ground(t, x, y), 0.5 * d, h + SINK);
                (vec![rigid(ObjectKind::Post, shape, material)], 0.5 * d)
            },
            |_| 0.5 * ind.post_diameter[1],
        )?;

        // Forest.
        let n = self.count(p.trunks);
        self.place_rigid(
            "trunk",
            n,
            terrain,
            &mut out,
            |rng, t, x, y| {
                // Diameters skewed to thin trees (square of a uniform), as in natural stands.
                let u: f64 = rng.random();
                let d = p.trunk_diameter[0] + (p.trunk_diameter[1] - p.trunk_diameter[0]) * u * u;
                let h = uniform(rng, p.trunk_height);
                let shape = ObjectShape::upright_cylinder(ground(t, x, y), 0.5 * d, h + SINK);
                (
                    vec![rigid(ObjectKind::Trunk, shape, Material::Bark)],
                    0.5 * d,
                )
            },
            |_| 0.5 * p.trunk_diameter[1],
        )?;
        let n = self.count(p.logs);
        self.place_rigid(
            "log",
            n,
            terrain,
            &mut out,
            |rng, t, x, y| {
                let d = uniform(rng, p.log_diameter);
                let len = uniform(rng, p.log_length);
                let yaw = rng.random_range(0.0..PI);
                let dv = Vector3::new(yaw.cos(), yaw.sin(), 0.0) * (0.5 * len);
                let (ax, ay) = (x - dv.x, y - dv.y);
                let (bx, by) = (x + dv.x, y + dv.y);
                let r = 0.5 * d;
                // Resting on the ground, slightly sunk.
                let a = Point3::new(ax, ay, t.height(ax, ay) + r - 0.3 * r);
                let b = Point3::new(bx, by, t.height(bx, by) + r - 0.3 * r);
                (
                    vec![rigid(
                        ObjectKind::Log,
                        ObjectShape::Capsule { a, b, radius: r },
                        Material::Wood,
                    )],
                    0.5 * len + r,
                )
            },
            |_| 0.5 * p.log_length[1],
        )?;
        let n = self.count(p.saplings);
        self.place_rigid(
            "sapling",
            n,
            terrain,
            &mut out,
            |rng, t, x, y| {
                let d = uniform(rng, p.sapling_diameter);
                let h = uniform(rng, p.sapling_height);
                let label = if d >= p.sapling_ntr_diameter {
                    Traversability::NonTraversable
                } else {
                    Traversability::Traversable
                };
                let shape = ObjectShape::upright_cylinder(ground(t, x, y), 0.5 * d, h + SINK);
                (
                    vec![SceneObject {
                        kind: ObjectKind::Sapling,
                        shape,
                        material: Material::Bark,
                        label,
                        extinction: None,
                    }],
                    0.5 * d,
                )
            },
            |_| 0.5 * p.sapling_diameter[1],
        )?;

        // Pliable media: they may overlap each other and the rigid objects.
        let n = self.count(p.grass_patches);
        for _ in 0..n {
            let x = self.rng.random_range(0.0..c.size.x);
            let y = self.rng.random_range(0.0..c.size.y);
            let r = uniform(&mut self.rng, p.grass_radius);
            let h = uniform(&mut self.rng, p.grass_height);
            out.push(SceneObject {
                kind: ObjectKind::Grass,
                shape: ObjectShape::upright_cylinder(ground(terrain, x, y), r, h + SINK),
                material: Material::Grass,
                label: Traversability::Traversable,
                extinction: Some(media.grass_extinction),
            });
        }
        let n = self.count(p.brambles);
        for _ in 0..n {
            let x = self.rng.random_range(0.0..c.size.x);
            let y = self.rng.random_range(0.0..c.size.y);
            let r = uniform(&mut self.rng, p.bramble_radius);
            let h = uniform(&mut self.rng, p.bramble_height);
            out.push(SceneObject {
                kind: ObjectKind::Bramble,
                shape: ObjectShape::upright_cylinder(ground(terrain, x, y), r, h + SINK),
                material: Material::Bramble,
                label: Traversability::Traversable,
                extinction: Some(media.bramble_extinction),
            });
        }
        let n = self.count(p.bushes);
        let start = c.start_xy();
        let mut placed = 0;
        for _ in 0..n * c.placement_attempts.max(1) {
            if placed == n {
                break;
            }
            let x = self.rng.random_range(0.0..c.size.x);
            let y = self.rng.random_range(0.0..c.size.y);
            let r = uniform(&mut self.rng, p.bush_radius);
            let density = uniform(&mut self.rng, p.bush_density);
            let ntr = density >= p.bush_ntr_density;
            if ntr && (x - start.x).hypot(y - start.y) < c.start_clearance + r {
                continue;
            }
            placed += 1;
            let center = Point3::new(x, y, terrain.height(x, y) + 0.8 * r);
            // No draw unless some crowns are columnar: the default bushes stay as they were.
            let column =
                p.bush_column_fraction > 0.0 && self.rng.random_bool(p.bush_column_fraction);
            let shape = if column {
                // A vertical capsule `aspect · 2r` tall whose bottom sits where a ball's would.
                let aspect = uniform(&mut self.rng, p.bush_column_aspect).max(1.0);
                let top = center + Vector3::z() * ((aspect - 1.0) * 2.0 * r);
                ObjectShape::Capsule {
                    a: center,
                    b: top,
                    radius: r,
                }
            } else {
                ObjectShape::Ball { center, radius: r }
            };
            out.push(SceneObject {
                kind: ObjectKind::Bush,
                shape,
                material: Material::Foliage,
                label: if ntr {
                    Traversability::NonTraversable
                } else {
                    Traversability::Traversable
                },
                extinction: Some(density.max(1e-3) * media.bush_max_extinction),
            });
        }
        if placed < n {
            return Err(ForestSimError::Placement {
                kind: "bush",
                requested: n,
                placed,
            });
        }
        // Hedges last (and only when asked for), so scenes without them are unchanged.
        if p.hedges > 0.0 {
            self.hedges(terrain, &mut out)?;
        }
        Ok(out)
    }

    /// Place the hedge rows: oriented boxes of foliage resting on the ground.
    fn hedges(&mut self, terrain: &Terrain, out: &mut Vec<SceneObject>) -> Result<()> {
        let c = self.config;
        let p = &c.population;
        let n = self.count(p.hedges);
        let start = c.start_xy();
        let mut placed = 0;
        for _ in 0..n * c.placement_attempts.max(1) {
            if placed == n {
                break;
            }
            let x = self.rng.random_range(0.0..c.size.x);
            let y = self.rng.random_range(0.0..c.size.y);
            let len = uniform(&mut self.rng, p.hedge_length);
            let width = uniform(&mut self.rng, p.hedge_width);
            let h = uniform(&mut self.rng, p.hedge_height);
            let yaw = self.rng.random_range(0.0..PI);
            let density = uniform(&mut self.rng, p.bush_density);
            let ntr = density >= p.bush_ntr_density;
            let reach = 0.5 * len.hypot(width);
            if ntr && (x - start.x).hypot(y - start.y) < c.start_clearance + reach {
                continue;
            }
            placed += 1;
            let z = terrain.height(x, y) - SINK + 0.5 * h;
            let pose = Isometry3::from_parts(
                Translation3::new(x, y, z),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
            );
            out.push(SceneObject {
                kind: ObjectKind::Hedge,
                shape: ObjectShape::Box {
                    pose,
                    half_extents: Vector3::new(0.5 * len, 0.5 * width, 0.5 * h + SINK),
                },
                material: Material::Foliage,
                label: if ntr {
                    Traversability::NonTraversable
                } else {
                    Traversability::Traversable
                },
                extinction: Some(density.max(1e-3) * c.media.bush_max_extinction),
            });
        }
        if placed < n {
            return Err(ForestSimError::Placement {
                kind: "hedge",
                requested: n,
                placed,
            });
        }
        Ok(())
    }
}
