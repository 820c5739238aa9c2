//! Scenes for tests, built one way in every crate's tests: [`SceneBuilder`] for the scene,
//! [`car`] for an agent, [`convoy`] for the common case of cars driving straight. Compiled for
//! this crate's tests and, through the `testing` feature, for the other crates' (their
//! dev-dependencies switch it on); never part of a release build.

use nalgebra::Point2;

use crate::{AgentClass, AgentId, AgentState, Frame, Handedness, MapLayer, Pose2, Provenance, Scene};

/// A scene under construction: right-hand traffic at 10 Hz, no frames, no map, from dataset `t`.
#[derive(Clone, Debug)]
pub struct SceneBuilder {
    scene: Scene,
}

impl SceneBuilder {
    /// An empty scene named `sequence`.
    pub fn new(sequence: &str) -> Self {
        SceneBuilder {
            scene: Scene {
                provenance: Provenance::new("t", sequence),
                frame_rate: 10.0,
                handedness: Handedness::Right,
                frames: Vec::new(),
                map: Vec::new(),
            },
        }
    }

    /// Frames per second (set it before adding frames: their times follow it).
    pub fn rate(mut self, fps: f64) -> Self {
        self.scene.frame_rate = fps;
        self
    }

    /// The side traffic keeps to.
    pub fn handedness(mut self, h: Handedness) -> Self {
        self.scene.handedness = h;
        self
    }

    /// The static layers.
    pub fn map(mut self, layers: Vec<MapLayer>) -> Self {
        self.scene.map = layers;
        self
    }

    /// `n` more frames: frame `f` (counted from the scene's first) at `f / rate` seconds, the
    /// ego at `ego(f)`, the agents `agents(f)`.
    pub fn frames(mut self, n: usize, ego: impl Fn(usize) -> Pose2, agents: impl Fn(usize) -> Vec<AgentState>) -> Self {
        let first = self.scene.frames.len();
        for f in first..first + n {
            let time = f as f64 / self.scene.frame_rate;
            self.scene.frames.push(Frame { time, ego: ego(f), agents: agents(f) });
        }
        self
    }

    /// One more frame with `agents`, the ego at the origin.
    pub fn frame(self, agents: Vec<AgentState>) -> Self {
        self.frames(1, |_| Pose2::new(0.0, 0.0, 0.0), |_| agents.clone())
    }

    /// The scene.
    pub fn build(self) -> Scene {
        self.scene
    }
}

/// Car `id`, 4 m x 2 m, at `(x, y)` heading along +x, speed unknown; change the rest with struct
/// update syntax (`AgentState { heading: 0.3, ..car(1, 0.0, 0.0) }`).
pub fn car(id: u32, x: f64, y: f64) -> AgentState {
    AgentState {
        id: AgentId(id),
        class: AgentClass::Car,
        position: Point2::new(x, y),
        heading: 0.0,
        length: 4.0,
        width: 2.0,
        speed: None,
    }
}

/// `n` cars driving along +x at 10 m/s from x = 5 m, `spacing_m` apart sideways (car `i` at
/// y = i x spacing), beside an ego standing at the origin; `seconds` long at `fps`, no map.
pub fn convoy(name: &str, fps: f64, seconds: f64, n: u32, spacing_m: f64) -> Scene {
    SceneBuilder::new(name)
        .rate(fps)
        .frames(
            crate::frames_in(seconds, fps),
            |_| Pose2::new(0.0, 0.0, 0.0),
            |f| {
                (0..n)
                    .map(|i| AgentState {
                        speed: Some(10.0),
                        ..car(i + 1, 5.0 + 10.0 * f as f64 / fps, spacing_m * i as f64)
                    })
                    .collect()
            },
        )
        .build()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_follow_the_rate_and_continue_from_the_last() {
        let s = SceneBuilder::new("s")
            .rate(5.0)
            .frame(vec![car(1, 0.0, 0.0)])
            .frames(2, |f| Pose2::new(f as f64, 0.0, 0.0), |f| vec![car(1, f as f64, 0.0)])
            .build();
        let times: Vec<f64> = s.frames.iter().map(|f| f.time).collect();
        assert_eq!(times, [0.0, 0.2, 0.4]);
        assert_eq!(s.frames[2].ego.position.x, 2.0);
        assert_eq!(s.provenance.sequence, "s");
    }

    #[test]
    fn a_convoy_drives_at_ten_metres_a_second() {
        let s = convoy("c", 10.0, 2.0, 2, 3.0);
        assert_eq!(s.frames.len(), 20);
        let (a, b) = (&s.frames[0].agents[1], &s.frames[10].agents[1]);
        assert_eq!((a.position.y, b.position.x - a.position.x), (3.0, 10.0));
    }
}
