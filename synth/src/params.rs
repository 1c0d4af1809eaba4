//! The scene parameters that shape a clip's future, as named numbers
//! ([`Clip::scene_parameters`](crate::Clip::scene_parameters)): each is visible in the frames up to the entry (the
//! needle's size, shape and pose, the grasper beside the entry point) or follows from what
//! is visible there (the exit point, where the needle's circle meets the tissue; the
//! grasper's waiting place at the exit, along its axis), so a model that reads these
//! frames can know them; the observed path alone does not give them. What shapes the
//! future but shows nowhere in advance (how far the grasper pulls, speeds, pauses,
//! tremor) is not among them.

use crate::camera::Camera;
use crate::grasper::Grasper;
use crate::math::DEG;
use crate::motion::{Motion, Needle};

/// Number of scene parameters.
pub(crate) const N_SCENE: usize = 19;

/// The names of [`Clip::scene_parameters`](crate::Clip::scene_parameters), in order. Positions are screen pixels (x
/// right, y down) of the frame named; directions are unit vectors on the tissue plane
/// (x right, y down); angles in degrees.
///
/// | name | meaning |
/// |---|---|
/// | `zoom` | camera zoom (screen pixels per world pixel) |
/// | `needle_radius_px` | needle radius on screen |
/// | `needle_tilt_deg` | tilt of the needle's plane from the vertical, signed by the side it leans to |
/// | `needle_centre_x`, `needle_centre_y` | the needle circle's centre when the tip touches the entry point (frame of keyframe 3) |
/// | `bite_deg` | how far the needle turns under the tissue, entry to exit |
/// | `bite_dir_x`, `bite_dir_y` | direction across the wound, from the entry to the exit point (the needle's plane) |
/// | `entry_x`, `entry_y` | the entry point (frame of keyframe 3) |
/// | `exit_x`, `exit_y` | the exit point on the far side of the wound, where the needle's circle meets the tissue (frame of the exit) |
/// | `grasper_axis_x`, `grasper_axis_y` | the grasper's axis on the tissue plane, toward its port: it pulls the needle out along it |
/// | `grasper_elevation_deg` | elevation of the grasper's shaft above the tissue |
/// | `grasper_steady_x`, `grasper_steady_y` | the grasper's jaw tips beside the entry point (frame of keyframe 3) |
/// | `grasper_wait_x`, `grasper_wait_y` | its open jaw tips waiting at the exit point (when they arrive there) |
pub const SCENE_PARAMETERS: [&str; N_SCENE] = [
    "zoom",
    "needle_radius_px",
    "needle_tilt_deg",
    "needle_centre_x",
    "needle_centre_y",
    "bite_deg",
    "bite_dir_x",
    "bite_dir_y",
    "entry_x",
    "entry_y",
    "exit_x",
    "exit_y",
    "grasper_axis_x",
    "grasper_axis_y",
    "grasper_elevation_deg",
    "grasper_steady_x",
    "grasper_steady_y",
    "grasper_wait_x",
    "grasper_wait_y",
];

/// What [`scene_values`] reads from a clip under construction.
pub(crate) struct SceneInputs<'a> {
    pub cam: &'a Camera,
    pub needle: &'a Needle,
    pub motion: &'a Motion,
    pub grasper: &'a Grasper,
    pub entry: [f64; 2],
    pub exit: [f64; 2],
    pub t_exit: f64,
    /// Signed tilt, radians.
    pub tilt: f64,
    /// Bite angle, radians.
    pub phi: f64,
}

/// The values of [`SCENE_PARAMETERS`], in order.
pub(crate) fn scene_values(s: &SceneInputs<'_>) -> [f64; N_SCENE] {
    let cam = s.cam;
    let m = s.motion;
    let ground = |p: [f64; 2]| [p[0], p[1], 0.0];
    let c = cam.project(s.needle.c, m.t_entry);
    let entry = cam.project(ground(s.entry), m.t_entry);
    let exit = cam.project(ground(s.exit), s.t_exit);
    let steady = cam.project(s.grasper.steady, m.t_entry);
    let wait = cam.project(s.grasper.wait, s.grasper.t_move1);
    let e1 = s.needle.e1;
    [
        cam.zoom,
        s.needle.radius * cam.zoom,
        s.tilt / DEG,
        c[0],
        c[1],
        s.phi / DEG,
        e1[0],
        e1[1],
        entry[0],
        entry[1],
        exit[0],
        exit[1],
        s.grasper.axis[0],
        s.grasper.axis[1],
        libm::asin(s.grasper.dir[2].clamp(-1.0, 1.0)) / DEG,
        steady[0],
        steady[1],
        wait[0],
        wait[1],
    ]
}
