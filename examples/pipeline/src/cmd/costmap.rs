//! `costmap`: a TE cloud (x,y,z,prob) into costmap files around a robot position.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use costmap::{CellState, Costmap, CostmapConfig};
use nalgebra::Point3;

/// `costmap`.
#[derive(Args, Debug)]
pub struct CostmapArgs {
    /// TE cloud CSV with columns x, y, z, prob (p(TR)).
    #[arg(long)]
    te_cloud: PathBuf,
    /// Robot position `x,y,z`, metres (world frame).
    #[arg(long, value_parser = parse_point)]
    robot: Point3<f64>,
    /// Output directory for costmap.{png,pgm,yaml,npy}.
    #[arg(long)]
    out: PathBuf,
}

fn parse_point(s: &str) -> std::result::Result<Point3<f64>, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| format!("`{s}` is not x,y,z"))?;
    match v.as_slice() {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok(Point3::new(*x, *y, *z)),
        _ => Err(format!("`{s}` is not three finite numbers x,y,z")),
    }
}

/// Runs `costmap`.
pub fn cmd_costmap(a: &CostmapArgs) -> Result<()> {
    if !a.te_cloud.exists() {
        bail!("{}: no such file", a.te_cloud.display());
    }
    let points = costmap::read_te_cloud_csv(&a.te_cloud)?;
    let map = Costmap::from_points(&points, &a.robot, &CostmapConfig::default())
        .with_context(|| format!("{}", a.te_cloud.display()))?;
    let files = map.write_all(&a.out)?;
    eprintln!(
        "{}: {} x {} cells ({} observed, {} virtual, {} unknown) from {} points",
        files.png.parent().unwrap_or(&a.out).display(),
        map.cols(),
        map.rows(),
        map.count(CellState::Observed),
        map.count(CellState::Virtual),
        map.count(CellState::Unknown),
        points.len()
    );
    Ok(())
}
