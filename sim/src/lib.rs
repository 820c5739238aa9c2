//! Scenes, grids and the one rasteriser of the `infer` harness.
//!
//! Synthetic scenes (SUMO traffic, rapier2d layouts) and real ones (KITTI) are all
//! [`Scene`]s in metric world coordinates, and every grid anywhere in the project comes from
//! [`Rasterizer`]. The grid convention is documented once, in [`grid`].
//!
//! ```
//! use infer_sim::{AgentClass, AgentId, AgentState, Channel, Frame, GridSpec, Handedness, Pose2,
//!                 Provenance, Rasterizer, Scene};
//! use nalgebra::Point2;
//!
//! let car = AgentState { id: AgentId(7), class: AgentClass::Car, position: Point2::new(10.0, 0.0),
//!                        heading: 0.0, length: 4.0, width: 2.0, speed: Some(8.0) };
//! let scene = Scene {
//!     provenance: Provenance::new("doc", "0"),
//!     frame_rate: 10.0, handedness: Handedness::Right, map: vec![],
//!     frames: vec![Frame { time: 0.0, ego: Pose2::new(0.0, 0.0, 0.0), agents: vec![car] }],
//! };
//! let grid = Rasterizer::new(GridSpec::NETWORK).render(&scene, 0, Some(AgentId(7)));
//! // 10 m ahead on the ego's axis: the corner of cells (127|128, 19|20), each near the peak.
//! assert!(grid.at(Channel::Target, 127, 20) > 0.9 && grid.at(Channel::Target, 128, 19) > 0.9);
//! assert!(grid.at(Channel::Vehicles, 127, 20) == 0.0); // the VoI is not an "other vehicle"
//! ```

pub mod error;
pub mod geometry;
pub mod grid;
pub mod import;
pub mod named;
pub mod raster;
pub mod render;
pub mod scene;
pub mod synth;
#[cfg(any(test, feature = "testing"))]
pub mod testing;
pub mod validate;

pub use error::{Result, SimError};
pub use geometry::{Affine2, Pose2, wrap_angle};
pub use grid::{Channel, Grid, GridSpec};
pub use named::Named;
pub use raster::{RasterParameters, Rasterizer};
pub use scene::{
    AgentClass, AgentId, AgentState, ClassRaster, Frame, Georef, Handedness, Interpolation, MapLayer, Polygon,
    Polyline, Provenance, RasterLayer, Scene, StaticChannel, Track, VectorLayer, frames_in,
};
