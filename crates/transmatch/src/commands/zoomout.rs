//! `--zoomout [K]`, shared by `register`, `match` and `eval`: spectral refinement of a map
//! (docs/method.md, "Spectral refinement").
use tm_spectral::ZoomOutOptions;

/// ZoomOut options of a command.
#[derive(clap::Args, Debug, Clone, Copy)]
pub struct ZoomOutArgs {
    /// Refine the map with ZoomOut up to K eigenfunctions (default 100): the shapes' cotangent
    /// Laplacians when they are meshes, point-cloud Laplacians otherwise.
    #[arg(long, value_name = "K", num_args = 0..=1, default_missing_value = "100", value_parser = crate::cli::at_least_one)]
    pub zoomout: Option<usize>,
    /// Eigenfunctions of ZoomOut's first round.
    #[arg(long, value_name = "K0", default_value_t = 40, value_parser = crate::cli::at_least_one, requires = "zoomout")]
    pub zoomout_from: usize,
    /// Eigenfunctions added per ZoomOut round.
    #[arg(long, value_name = "S", default_value_t = 5, value_parser = crate::cli::at_least_one, requires = "zoomout")]
    pub zoomout_step: usize,
    /// Points of each shape ZoomOut's intermediate rounds use (drawn in proportion to surface
    /// area; 0: all); the last round maps every point.
    #[arg(long, value_name = "N", default_value_t = tm_spectral::zoomout::DEFAULT_SAMPLES, requires = "zoomout")]
    pub zoomout_samples: usize,
    /// Geodesic landmarks that first rematch the points the two registrations disagree on where
    /// their match is grossly wrong (meshes; `match`, `batch match`, `eval`; 0: none)
    #[arg(long, value_name = "L", default_value_t = tm_spectral::landmarks::DEFAULT_LANDMARKS, requires = "zoomout")]
    pub zoomout_landmarks: usize,
    /// Leave out the surface fit after ZoomOut (A's surface fitted onto B as rigidly as
    /// possible, its ends such as fingertips pulled onto the ends of B they match, each vertex
    /// then matched to its nearest B vertex; meshes with landmarks; `match`, `batch match`,
    /// `eval`).
    #[arg(long, requires = "zoomout")]
    pub no_surface_fit: bool,
}

impl ZoomOutArgs {
    /// The schedule asked for, `None` without `--zoomout`.
    pub fn options(&self) -> Option<ZoomOutOptions> {
        self.zoomout.map(|k| ZoomOutOptions {
            k_start: self.zoomout_from.min(k),
            k_end: k,
            step: self.zoomout_step,
            samples: self.zoomout_samples,
            landmarks: self.zoomout_landmarks,
            surface_fit: !self.no_surface_fit,
        })
    }
}
