//! The pipeline's results as ROS 2 messages: the costmap as a `nav_msgs/msg/OccupancyGrid`
//! (as map_server publishes maps) and the TE cloud as a `sensor_msgs/msg/PointCloud2`; used
//! by `run --out-bag` and the live node.

use costmap::Costmap;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use voxmap::VoxelKey;

use super::Result;
use super::msgs::{Header, OccupancyGrid};
use super::pointcloud2::{Datatype, PointField, write_point_cloud2};

/// The costmap as a `nav_msgs/msg/OccupancyGrid`: the cells' Nav2 costs mapped as the
/// map_server export does ([`costmap::occupancy_value`]: 1–99 traversable, 100 lethal, -1
/// unknown), row-major from the window's minimum corner (its
/// lowest voxel level's bottom for z), x fastest.
pub fn occupancy_grid(costmap: &Costmap, frame: &str, stamp: f64) -> OccupancyGrid {
    let (cols, rows) = (costmap.cols(), costmap.rows());
    let o = costmap.origin();
    // Both are row-major from the minimum-y row, x fastest.
    let data = costmap
        .nav2_costs()
        .iter()
        .map(|&v| costmap::occupancy_value(v))
        .collect();
    OccupancyGrid {
        header: Header {
            stamp,
            frame_id: frame.to_string(),
        },
        resolution: costmap.resolution() as f32,
        width: cols as u32,
        height: rows as u32,
        origin: Isometry3::from_parts(
            Translation3::new(o.x, o.y, costmap.window_min().z),
            UnitQuaternion::identity(),
        ),
        data,
    }
}

/// The TE cloud as a `PointCloud2`: voxel centres `x y z` float32, `prob` float32 (p(TR)),
/// `rgb` float32 (packed 0x00RRGGBB: red NTR to green TR).
pub fn te_cloud(
    te: &[(VoxelKey, f32)],
    resolution: f64,
    frame: &str,
    stamp: f64,
) -> Result<Vec<u8>> {
    let f = |name: &str, offset: u32| PointField {
        name: name.into(),
        offset,
        datatype: Datatype::Float32,
        count: 1,
    };
    let fields = [f("x", 0), f("y", 4), f("z", 8), f("prob", 12), f("rgb", 16)];
    let mut data = Vec::with_capacity(te.len() * 20);
    for (key, prob) in te {
        let c = key.center(resolution);
        let p = prob.clamp(0.0, 1.0);
        let (red, green) = (
            (255.0 * (1.0 - p)).round() as u32,
            (255.0 * p).round() as u32,
        );
        let rgb = f32::from_bits((red << 16) | (green << 8));
        for v in [c.x as f32, c.y as f32, c.z as f32, *prob, rgb] {
            data.extend_from_slice(&v.to_le_bytes());
        }
    }
    let header = Header {
        stamp,
        frame_id: frame.to_string(),
    };
    write_point_cloud2(&header, &fields, 20, &data)
}
