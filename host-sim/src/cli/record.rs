//! `yopo record`: write depth frames, odometry and camera info to a ROS 2 MCAP (a flown or
//! scripted simulator flight, or a PCL depth-TIFF sequence); see [`crate::recording::record`].

use std::path::PathBuf;

use clap::Parser;

use super::choice;
use crate::recording::record::{record, RecordOptions};
use crate::recording::write::Encodings;
use crate::world::camera::Intrinsics;
use crate::world::MazeKind;

/// `yopo record` options.
#[derive(Debug, Parser)]
pub struct RecordArgs {
    /// Output: an `.mcap` file, or any other name for a rosbag2 directory (MCAP storage:
    /// `NAME/NAME_0.mcap` + `metadata.yaml`, what `ros2 bag play NAME` expects).
    #[arg(long, short, default_value = "yopo-record.mcap")]
    pub out: PathBuf,
    /// Convert a PCL depth-TIFF sequence (directory with `*_depth.tiff` and
    /// `intrinsics.xml`) instead of simulating.
    #[arg(long, value_name = "DIR")]
    pub from_tiff: Option<PathBuf>,
    /// World type.
    #[arg(long, default_value_t = MazeKind::Forest, value_parser = choice::<MazeKind>(&MazeKind::NAMES))]
    pub world: MazeKind,
    /// World seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Goal in the world frame, metres `x,y,z` (start: 0,0,2).
    #[arg(long, value_parser = super::parse_vec3, default_value = "20,0,2")]
    pub goal: [f32; 3],
    /// Speed, m/s (deploy speed of the flown planner, cruise speed of the script).
    #[arg(long, default_value_t = 3.0)]
    pub speed: f32,
    /// Fly the scripted reactive path instead of the closed loop with the baseline planner.
    #[arg(long)]
    pub scripted: bool,
    /// Frames per second of the scripted flight (the closed loop renders at its 30 Hz).
    #[arg(long, default_value_t = 30.0)]
    pub rate: f32,
    /// Longest flight, s.
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f32,
    /// Depth camera of the simulated flight: `upstream` (160 x 90, 90 deg), `d435`
    /// (848 x 480, 87 deg) or `d435-424x240`; its intrinsics go into `CameraInfo`.
    #[arg(long, default_value = "upstream", value_parser = super::parse_camera)]
    pub camera: Intrinsics,
    /// Depth encodings to write.
    #[arg(long, default_value_t = Encodings::Both, value_parser = choice::<Encodings>(&Encodings::NAMES))]
    pub encoding: Encodings,
}

impl RecordArgs {
    /// The library's options for these arguments.
    pub fn options(&self) -> RecordOptions {
        RecordOptions {
            out: self.out.clone(),
            from_tiff: self.from_tiff.clone(),
            world: self.world,
            seed: self.seed,
            goal: self.goal,
            speed: self.speed,
            scripted: self.scripted,
            rate: self.rate,
            timeout: self.timeout,
            encoding: self.encoding,
            camera: self.camera,
            progress: true,
        }
    }
}

/// Runs `yopo record`.
pub fn run(args: RecordArgs) -> anyhow::Result<()> {
    println!("{}", record(&args.options())?);
    Ok(())
}
