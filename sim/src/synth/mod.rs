//! Synthetic scenes: SUMO traffic on generated road networks, static layouts placed with
//! rapier2d, a ray-cast sensor model, and datasets written as shards.
//!
//! The pipeline for one shard: [`scenario`] (what to make) -> [`network`] (SUMO's tools write
//! the net and the demand) -> [`sumo`] (libsumo runs it: a [`traffic::TrafficLog`]) ->
//! [`layout`] (buildings, vegetation, parked cars, kerbs around the roads) -> [`sensor`] (what
//! the ego sees) -> [`scenes`] (ego-centred [`crate::Scene`]s at each output frame rate) ->
//! [`shard`] (files and manifest). Synthetic scenes are ordinary [`crate::Scene`]s: the same
//! rasteriser, episodes and ADE suite read them as read KITTI.

pub mod layout;
pub mod network;
pub mod scenario;
pub mod scenes;
pub mod sensor;
pub mod shard;
pub mod sumo;
pub mod traffic;

pub use scenario::{Scenario, SensorMode};
pub use shard::{Manifest, ShardFile, load_dataset};
pub use sumo::{SumoInstall, simulate};
pub use traffic::{RoadGeometry, TrafficLog};
