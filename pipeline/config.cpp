#include "pipeline/config.hpp"

#include <algorithm>

#include "core/error.hpp"

namespace lungplan::pipeline {

namespace {

using config::Kind;
using S = std::vector<std::string>;

void declare_top(config::Schema<Config>& s) {
  s.add(
      {.key = "workspace", .help = "Folder this run writes", .kind = Kind::path, .flag = "workspace"},
      [](Config & c) -> auto& { return c.workspace; });
  s.add(
      {.key = "threads",
       .help = "Worker threads, 0 = all cores; one thread and a seed replay a run exactly",
       .min = 0,
       .max = 256,
       .flag = "threads",
       .stages = {"plan"}},
      [](Config & c) -> auto& { return c.threads; });
}

void declare_input(config::Schema<Config>& s) {
  const S seg = {"segmentation"};
  s.add(
      {.key = "input.ct",
       .help = "CT to segment: a DICOM series folder or a .nii/.nii.gz/.nrrd/.mha file",
       .kind = Kind::path,
       .flag = "ct",
       .stages = seg},
      [](Config & c) -> auto& { return c.input.ct; });
  s.add(
      {.key = "input.series",
       .help = "The series of a DICOM folder to read: its Series Instance UID or its description (default: the "
               "thinnest complete axial CT series, named in the manifest)",
       .flag = "series",
       .stages = seg},
      [](Config & c) -> auto& { return c.input.series; });
  s.add(
      {.key = "input.dicom_resample",
       .help = "Resample a DICOM series with a missing slice or uneven steps onto even steps, with a warning, "
               "instead of refusing it (exit 3)",
       .flag = "dicom-resample",
       .stages = seg},
      [](Config & c) -> auto& { return c.input.dicom_resample; });
  s.add(
      {.key = "input.masks.airways",
       .help = "Existing airway lumen mask (Med-MPD bronchialTree)",
       .kind = Kind::path,
       .flag = "airways",
       .stages = seg},
      [](Config & c) -> auto& { return c.input.masks.airways; });
  s.add(
      {.key = "input.masks.vessels",
       .help = "Existing large-vessel mask",
       .kind = Kind::path,
       .flag = "vessels",
       .stages = seg},
      [](Config & c) -> auto& { return c.input.masks.vessels; });
  s.add(
      {.key = "input.masks.lung",
       .help = "Existing lung interior mask (Med-MPD pleuralBoundary)",
       .kind = Kind::path,
       .flag = "lung",
       .stages = seg},
      [](Config & c) -> auto& { return c.input.masks.lung; });
  s.add(
      {.key = "input.masks.fissures",
       .help = "Existing fissure mask; lobes are the lung's parts between fissures",
       .kind = Kind::path,
       .flag = "fissures",
       .stages = seg},
      [](Config & c) -> auto& { return c.input.masks.fissures; });
  s.add(
      {.key = "input.masks.lobes",
       .help = "Existing lobe label volume (labels 1 and up)",
       .kind = Kind::path,
       .flag = "lobes",
       .stages = seg},
      [](Config & c) -> auto& { return c.input.masks.lobes; });
  s.add(
      {.key = "input.masks.nodules",
       .help = "Existing nodule mask; each nodule's centre becomes a target",
       .kind = Kind::path,
       .flag = "nodules",
       .stages = seg},
      [](Config & c) -> auto& { return c.input.masks.nodules; });
  const S ph = {"phantom"};
  s.add(
      {.key = "input.phantom.seed",
       .help = "Seed of the synthetic chest CT",
       .min = 0,
       .max = 2147483647.0,
       .flag = "phantom-seed",
       .stages = ph},
      [](Config & c) -> auto& { return c.input.phantom.seed; });
  s.add(
      {.key = "input.phantom.preset",
       .help = "Grid: full = 0.6 x 0.6 x 1.0 mm, 512 x 512 x 350 (the paper's scanner); small = 1.5 mm, 200^3",
       .flag = "preset",
       .stages = ph},
      [](Config & c) -> auto& { return c.input.phantom.preset; });
  s.add(
      {.key = "input.phantom.noise_hu",
       .help = "Standard deviation of the scanner noise",
       .unit = "HU",
       .min = 0,
       .max = 200,
       .flag = "phantom-noise-hu",
       .stages = ph},
      [](Config & c) -> auto& { return c.input.phantom.noise_hu; });
  s.add(
      {.key = "input.phantom.blur_mm",
       .help = "Gaussian sigma of the scanner point spread",
       .unit = "mm",
       .min = 0,
       .max = 3,
       .flag = "phantom-blur-mm",
       .stages = ph},
      [](Config & c) -> auto& { return c.input.phantom.blur_mm; });
  s.add(
      {.key = "input.phantom.nodules", .help = "Number of nodules (targets) placed", .min = 0, .max = 20, .stages = ph},
      [](Config & c) -> auto& { return c.input.phantom.nodules; });
  s.add(
      {.key = "input.phantom.min_airway_diameter_mm",
       .help = "Airways end below this lumen diameter; 0 = three voxels of the preset",
       .unit = "mm",
       .min = 0,
       .max = 10,
       .stages = ph},
      [](Config & c) -> auto& { return c.input.phantom.min_airway_diameter_mm; });
}

void declare_targets_and_robot(config::Schema<Config>& s) {
  const S pl = {"plan"};
  s.add(
      {.key = "targets.file",
       .help = "CSV of targets with columns x,y,z and an optional id",
       .kind = Kind::path,
       .flag = "targets",
       .stages = pl},
      [](Config & c) -> auto& { return c.targets.file; });
  s.add(
      {.key = "targets.points", .help = "Targets given inline", .unit = "mm", .stages = pl},
      [](Config & c) -> auto& { return c.targets.points; });
  s.add(
      {.key = "targets.frame", .help = "Frame of the target coordinates", .flag = "frame", .stages = pl},
      [](Config & c) -> auto& { return c.targets.frame; });

  const S robot = {"reach", "plan", "export"};
  s.add(
      {.key = "robot.bronchoscope_diameter_mm",
       .help = "Bronchoscope diameter d_bronch",
       .unit = "mm",
       .min = 0.5,
       .max = 20,
       .stages = robot},
      [](Config & c) -> auto& { return c.robot.bronchoscope_diameter_mm; });
  s.add(
      {.key = "robot.bronchoscope_min_radius_mm",
       .help = "Tightest bend of the bronchoscope's path, at least its radius",
       .unit = "mm",
       .min = 0.25,
       .max = 1000,
       .stages = robot},
      [](Config & c) -> auto& { return c.robot.bronchoscope_min_radius_mm; });
  s.add(
      {.key = "robot.tube_diameter_mm",
       .help = "Piercing tube diameter d_tube",
       .unit = "mm",
       .min = 0.1,
       .max = 10,
       .stages = robot},
      [](Config & c) -> auto& { return c.robot.tube_diameter_mm; });
  s.add(
      {.key = "robot.tube_max_length_mm",
       .help = "Piercing tube maximum length l_tube",
       .unit = "mm",
       .min = 1,
       .max = 200,
       .stages = robot},
      [](Config & c) -> auto& { return c.robot.tube_max_length_mm; });
  s.add(
      {.key = "robot.tube_max_angle_deg",
       .help = "Maximum piercing angle theta_tube",
       .unit = "deg",
       .min = 0,
       .max = 90,
       .stages = robot},
      [](Config & c) -> auto& { return c.robot.tube_max_angle_deg; });
  s.add(
      {.key = "robot.needle_diameter_mm",
       .help = "Needle diameter d_needle",
       .unit = "mm",
       .min = 0.1,
       .max = 5,
       .stages = robot},
      [](Config & c) -> auto& { return c.robot.needle_diameter_mm; });
  s.add(
      {.key = "robot.needle_max_length_mm",
       .help = "Needle maximum insertion length l_needle",
       .unit = "mm",
       .min = 1,
       .max = 500,
       .stages = robot},
      [](Config & c) -> auto& { return c.robot.needle_max_length_mm; });
  s.add(
      {.key = "robot.needle_min_radius_mm",
       .help = "Needle minimum radius of curvature r_curve",
       .unit = "mm",
       .min = 1,
       .max = 10000,
       .stages = robot},
      [](Config & c) -> auto& { return c.robot.needle_min_radius_mm; });
}

void declare_segmentation(config::Schema<Config>& s) {
  const S seg = {"segmentation"};
  s.add(
      {.key = "segmentation.body_threshold_hu",
       .help = "Tissue lies above, air below",
       .unit = "HU",
       .min = -1000,
       .max = 200,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.body_threshold_hu; });
  s.add(
      {.key = "segmentation.lung_threshold_hu",
       .help = "Lung parenchyma lies below",
       .unit = "HU",
       .min = -1000,
       .max = 0,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.lung_threshold_hu; });
  s.add(
      {.key = "segmentation.min_lung_volume_ml",
       .help = "Smaller low-density regions are not lungs",
       .unit = "ml",
       .min = 1,
       .max = 5000,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.min_lung_volume_ml; });
  s.add(
      {.key = "segmentation.lung_closing_mm",
       .help = "Closing radius that smooths the lung boundary",
       .unit = "mm",
       .min = 0,
       .max = 20,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.lung_closing_mm; });
  s.add(
      {.key = "segmentation.airway.seed",
       .help = "A point in the trachea lumen; found automatically when absent",
       .unit = "mm",
       .flag = "seed-point",
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.trachea_seed; });
  s.add(
      {.key = "segmentation.airway.seed_frame", .help = "Frame of the seed point", .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.seed_frame; });
  s.add(
      {.key = "segmentation.airway.start_threshold_hu",
       .help = "Region growing starts at this threshold",
       .unit = "HU",
       .min = -1100,
       .max = -500,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.airway_start_threshold_hu; });
  s.add(
      {.key = "segmentation.airway.max_threshold_hu",
       .help = "Region growing never goes above this threshold",
       .unit = "HU",
       .min = -1000,
       .max = -300,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.airway_max_threshold_hu; });
  s.add(
      {.key = "segmentation.airway.threshold_step_hu",
       .help = "Threshold increment per growing step",
       .unit = "HU",
       .min = 1,
       .max = 100,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.airway_threshold_step_hu; });
  s.add(
      {.key = "segmentation.airway.leak_growth",
       .help = "A step that multiplies the lumen volume by more than this is a leak and is rolled back",
       .min = 1.05,
       .max = 10,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.airway_leak_growth; });
  s.add(
      {.key = "segmentation.airway.max_volume_ml",
       .help = "A lumen larger than this is a leak",
       .unit = "ml",
       .min = 10,
       .max = 2000,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.airway_max_volume_ml; });
  s.add(
      {.key = "segmentation.airway.refine",
       .help = "Grow locally toward smaller bronchi after the global pass",
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.airway_refine; });
  s.add(
      {.key = "segmentation.airway.hole_mm2",
       .help =
           "Pockets the lumen encloses in a slice (axial, coronal or sagittal) up to this area are filled; 0 = none",
       .unit = "mm2",
       .min = 0,
       .max = 1000,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.airway_hole_mm2; });
  s.add(
      {.key = "segmentation.airway.refine_contrast_hu",
       .help = "In refinement, lumen must be this much darker than its surroundings",
       .unit = "HU",
       .min = 10,
       .max = 1000,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.airway_refine_contrast_hu; });
  s.add(
      {.key = "segmentation.airway.track",
       .help = "After refinement, follow each end of the airway tree on while a lumen shows (needs refine)",
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.airway_track; });
  s.add(
      {.key = "segmentation.airway.track_contrast_hu",
       .help = "In tip tracking, a disc across the branch must be this much darker than the ring around it, "
               "over 3 mm (at least 1.2 sigma of the noise)",
       .unit = "HU",
       .min = 5,
       .max = 500,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.airway_track_contrast_hu; });
  s.add(
      {.key = "segmentation.vessels.threshold_hu",
       .help = "Vessels lie above this inside the lung",
       .unit = "HU",
       .min = -900,
       .max = 300,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.vessel_threshold_hu; });
  s.add(
      {.key = "segmentation.vessels.large_radius_mm",
       .help = "Vessels at least this thick are obstacles",
       .unit = "mm",
       .min = 0.3,
       .max = 10,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.large_vessel_radius_mm; });
  s.add(
      {.key = "segmentation.vessels.min_scale_mm",
       .help = "Smallest vesselness scale (Frangi)",
       .unit = "mm",
       .min = 0.1,
       .max = 10,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.vesselness_min_scale_mm; });
  s.add(
      {.key = "segmentation.vessels.max_scale_mm",
       .help = "Largest vesselness scale (Frangi)",
       .unit = "mm",
       .min = 0.1,
       .max = 20,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.vesselness_max_scale_mm; });
  s.add(
      {.key = "segmentation.vessels.scales",
       .help = "Number of vesselness scales, spaced geometrically",
       .min = 1,
       .max = 12,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.vesselness_scales; });
  s.add(
      {.key = "segmentation.fissures",
       .help = "A fissure mask on the CT's grid; lobes are the parts between",
       .kind = Kind::path,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.fissures; });
  s.add(
      {.key = "segmentation.lobes.from_ct",
       .help = "With no fissure mask: find the fissures in the CT and the lobes between them (else whole lungs, "
               "with the reason in the manifest)",
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.lobes_from_ct; });
  s.add(
      {.key = "segmentation.lobes.min_scale_mm",
       .help = "Smallest fissure (sheetness) scale",
       .unit = "mm",
       .min = 0.3,
       .max = 5,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.fissure_min_scale_mm; });
  s.add(
      {.key = "segmentation.lobes.max_scale_mm",
       .help = "Largest fissure (sheetness) scale",
       .unit = "mm",
       .min = 0.3,
       .max = 5,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.fissure_max_scale_mm; });
  s.add(
      {.key = "segmentation.lobes.scales",
       .help = "Number of fissure scales, spaced geometrically",
       .min = 1,
       .max = 6,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.fissure_scales; });
  s.add(
      {.key = "segmentation.lobes.fissure_threshold",
       .help = "Sheetness (0 to 1) a fissure voxel reaches",
       .min = 0.01,
       .max = 1,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.fissure_threshold; });
  s.add(
      {.key = "segmentation.import_risk_falloff_mm",
       .help = "Imported masks without a CT: risk falls from 1 at a vessel to 0 at this distance",
       .unit = "mm",
       .min = 0.1,
       .max = 50,
       .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.import_risk_falloff_mm; });
  s.add(
      {.key = "segmentation.qc_images", .help = "Write QC images to qc/", .stages = seg},
      [](Config & c) -> auto& { return c.segmentation.qc_images; });
}

void declare_skeleton_and_reach(config::Schema<Config>& s) {
  const S sk = {"skeleton"};
  s.add(
      {.key = "skeleton.thinning",
       .help = "lee = Lee et al. 1994 exactly as ITK/Fiji/scikit-image; default = the same without its erasure "
               "of even-width parts",
       .flag = "thinning",
       .stages = sk},
      [](Config & c) -> auto& { return c.skeleton.thinning; });
  s.add(
      {.key = "skeleton.spur_length_factor",
       .help = "Spurs shorter than this times the local radius are pruned",
       .min = 0,
       .max = 10,
       .stages = sk},
      [](Config & c) -> auto& { return c.skeleton.spur_length_factor; });
  s.add(
      {.key = "skeleton.min_spur_length_mm",
       .help = "Spurs shorter than this are always pruned",
       .unit = "mm",
       .min = 0,
       .max = 20,
       .stages = sk},
      [](Config & c) -> auto& { return c.skeleton.min_spur_length_mm; });
  s.add(
      {.key = "skeleton.split_junctions",
       .help = "Split a junction where thinning joined two close bifurcations (a pair of its children leaves together)",
       .stages = sk},
      [](Config & c) -> auto& { return c.skeleton.split_junctions; });
  s.add(
      {.key = "skeleton.root",
       .help = "A point near the trachea's upper end; the top-most endpoint when absent",
       .unit = "mm",
       .flag = "root",
       .stages = sk},
      [](Config & c) -> auto& { return c.skeleton.root; });
  s.add(
      {.key = "skeleton.root_frame", .help = "Frame of skeleton.root", .stages = sk},
      [](Config & c) -> auto& { return c.skeleton.root_frame; });

  const S re = {"reach"};
  s.add(
      {.key = "reach.axis_step_mm",
       .help = "Spacing of the radius probes along each cylinder axis",
       .unit = "mm",
       .min = 0.05,
       .max = 5,
       .stages = re},
      [](Config & c) -> auto& { return c.reach.axis_step_mm; });
  s.add(
      {.key = "reach.rays",
       .help = "Directions probed in each plane perpendicular to the axis",
       .min = 8,
       .max = 720,
       .stages = re},
      [](Config & c) -> auto& { return c.reach.rays; });
  s.add(
      {.key = "reach.sphere_spacing_mm",
       .help = "Spacing of B's spheres; 0 = r_voxel of Eq. 1",
       .unit = "mm",
       .min = 0,
       .max = 10,
       .stages = re},
      [](Config & c) -> auto& { return c.reach.sphere_spacing_mm; });
}

void declare_planner_and_export(config::Schema<Config>& s) {
  const S pl = {"plan"};
  s.add(
      {.key = "planner.planner",
       .help = "backward = Algorithms 1-2; forward = the baseline after Kuntz et al.; needle_only = the needle alone "
               "from planner.start_pose (lungplan-plan --needle-only)",
       .flag = "planner",
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.planner; });
  s.add(
      {.key = "planner.start_pose",
       .help = "The needle's start pose for planner needle_only: a 4x4 rigid transform, four rows of four numbers "
               "(Med-MPD's start*.txt), in targets.frame; the third rotation column is the insertion direction",
       .kind = Kind::path,
       .flag = "start-pose",
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.start_pose; });
  s.add(
      {.key = "planner.goal_tolerance_mm",
       .help = "planner needle_only: the needle may end anywhere within this of the target (the UNC planner's goal "
               "tolerance is 1 mm); 0 = at the target",
       .unit = "mm",
       .min = 0,
       .max = 5,
       .flag = "goal-tolerance",
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.goal_tolerance_mm; });
  s.add(
      {.key = "planner.time_limit",
       .help = "Planning time per target",
       .unit = "s",
       .min = 0.001,
       .max = 86400,
       .flag = "time-limit",
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.time_limit_s; });
  s.add(
      {.key = "planner.iteration_limit",
       .help = "Iterations of each search thread before it stops, 0 = none (only the time limit); with one thread a "
               "run that stops on iterations replays exactly, however fast the machine",
       .min = 0,
       .max = 1e12,
       .flag = "iteration-limit",
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.iteration_limit; });
  s.add(
      {.key = "planner.first_only",
       .help = "Stop at the first plan instead of improving its cost",
       .flag = "first-only",
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.first_only; });
  s.add(
      {.key = "planner.seed", .help = "Random seed", .min = 0, .max = 4294967295.0, .flag = "seed", .stages = pl},
      [](Config & c) -> auto& { return c.planner.seed; });
  s.add(
      {.key = "planner.cost",
       .help = "Plan cost: integral of the risk map, of inverse clearance, length, or the risk's weighted by the "
               "robustness margin",
       .flag = "cost",
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.cost; });
  s.add(
      {.key = "planner.step_mm",
       .help = "RRT step s along the needle arc",
       .unit = "mm",
       .min = 0.1,
       .max = 50,
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.step_mm; });
  s.add(
      {.key = "planner.tube_step_mm",
       .help = "Step z along the piercing tube",
       .unit = "mm",
       .min = 0.05,
       .max = 5,
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.tube_step_mm; });
  s.add(
      {.key = "planner.pr_start",
       .help = "Pr_start: probability of a new target orientation",
       .min = 0,
       .max = 1,
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.pr_start; });
  s.add(
      {.key = "planner.pr_bias",
       .help = "Pr_bias: probability of sampling from B's cylinders (forward: the target)",
       .min = 0,
       .max = 1,
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.pr_bias; });
  s.add(
      {.key = "planner.geometric_constraints", .help = "Reject samples that cannot reach B (Fig. 6)", .stages = pl},
      [](Config & c) -> auto& { return c.planner.geometric_constraints; });
  s.add(
      {.key = "planner.aim_tubes",
       .help =
           "Backward planner: aim piercing tubes at B's axes from new nodes and target orientations (not in the paper)",
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.aim_tubes; });
  s.add(
      {.key = "planner.pr_shot",
       .help = "Backward planner with aim_tubes: probability of a one-arc shot from the target to an aim point of B, "
               "taken from the region samples (not in the paper)",
       .min = 0,
       .max = 1,
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.pr_shot; });
  s.add(
      {.key = "planner.tube_sweep",
       .help = "Backward planner with aim_tubes: when the trees have found nothing, sweep every tube from B on a "
               "lattice and try needles of one arc, of two and of many pieces from its ends; its counts explain a miss "
               "(not in the paper)",
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.tube_sweep; });
  s.add(
      {.key = "planner.sweep_after_iterations",
       .help = "Iterations of the first search with no plan before the tube sweep (iterations, not seconds, so that "
               "one thread stays deterministic)",
       .min = 0,
       .max = 1e12,
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.sweep_after_iterations; });
  s.add(
      {.key = "planner.sweep_angle_deg",
       .help = "The tube sweep's spacing of tube directions",
       .unit = "deg",
       .min = 0.25,
       .max = 15,
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.sweep_angle_deg; });
  s.add(
      {.key = "planner.tube_region",
       .help = "Where the piercing tube may run outside the airway lumen: lobe = inside the target's planning region "
               "(lobe, or lung) beyond the airway wall and clear of the fissures, so it never tunnels through the "
               "hilum or mediastinum; vessels = anywhere clear of the large vessels (the paper's letter)",
       .flag = "tube-region",
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.tube_region; });
  s.add(
      {.key = "planner.airway_wall_mm",
       .help = "Under tube_region lobe: the bronchial wall round the lumen, where the tube may lie outside the "
               "lung mask (segmental and lobar bronchi have walls of about 1-1.5 mm on CT)",
       .unit = "mm",
       .min = 0,
       .max = 5,
       .flag = "airway-wall",
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.airway_wall_mm; });
  s.add(
      {.key = "planner.tube_avoids_fissures",
       .help = "Under tube_region vessels: piercing tubes keep clear of the fissures as well as the large vessels "
               "(always so under lobe)",
       .flag = "tube-avoids-fissures",
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.tube_avoids_fissures; });
  s.add(
      {.key = "planner.forward_start_timeout",
       .help = "Forward planner: give up on a start pose after this",
       .unit = "s",
       .min = 0.01,
       .max = 3600,
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.forward_start_timeout_s; });
  s.add(
      {.key = "planner.local_optimisation",
       .help = "Polish each plan the search keeps by a local search over its tube and needle (lower cost, no less "
               "clearance, every constraint kept); not with first_only",
       .flag = "local-optimisation",
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.local_optimisation; });
  s.add(
      {.key = "planner.margin_time_limit",
       .help = "Time for a found plan's robustness margin (moved tube bases and turned tubes); 0 = none",
       .unit = "s",
       .min = 0,
       .max = 600,
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.margin_time_limit_s; });
  s.add(
      {.key = "planner.target_margin_mm",
       .help = "Extra clearance a target needs beyond the collision distance",
       .unit = "mm",
       .min = 0,
       .max = 20,
       .stages = pl},
      [](Config & c) -> auto& { return c.planner.target_margin_mm; });

  const S ex = {"export"};
  s.add(
      {.key = "export.obj", .help = "Write OBJ meshes with materials", .stages = ex},
      [](Config & c) -> auto& { return c.exporting.obj; });
  s.add(
      {.key = "export.stl", .help = "Write binary STL meshes", .stages = ex},
      [](Config & c) -> auto& { return c.exporting.stl; });
  s.add(
      {.key = "export.ply", .help = "Write PLY meshes with vertex colours", .stages = ex},
      [](Config & c) -> auto& { return c.exporting.ply; });
  s.add(
      {.key = "export.gltf", .help = "Write one GLB scene holding everything", .stages = ex},
      [](Config & c) -> auto& { return c.exporting.gltf; });
  s.add(
      {.key = "export.smoothing_iterations",
       .help = "Smoothing passes over each anatomy surface",
       .min = 0,
       .max = 100,
       .stages = ex},
      [](Config & c) -> auto& { return c.exporting.smoothing_iterations; });
  s.add(
      {.key = "export.decimation_ratio",
       .help = "Fraction of the extracted triangles kept",
       .min = 0.01,
       .max = 1,
       .stages = ex},
      [](Config & c) -> auto& { return c.exporting.decimation_ratio; });
  s.add(
      {.key = "export.cylinders", .help = "Also export B and P as meshes", .stages = ex},
      [](Config & c) -> auto& { return c.exporting.cylinders; });
  s.add(
      {.key = "export.images", .help = "Write review images per plan", .stages = ex},
      [](Config & c) -> auto& { return c.exporting.images; });
  s.add(
      {.key = "export.pages",
       .help = "Write a review page per plan (qc/review/<id>.html: three.js inlined, opens offline) and their index",
       .stages = ex},
      [](Config & c) -> auto& { return c.exporting.pages; });
  s.add(
      {.key = "export.page_screenshot",
       .help = "Screenshot the first plan's review page (qc/review/<id>.page.png) with headless Chromium when it is "
               "on PATH",
       .stages = ex},
      [](Config & c) -> auto& { return c.exporting.page_screenshot; });
  s.add(
      {.key = "export.decimator",
       .help = "fast = quadric edge collapse in passes; cgal = CGAL's edge collapse (about ten times slower)",
       .stages = ex},
      [](Config & c) -> auto& { return c.exporting.decimator; });
}

config::Schema<Config> declare_all() {
  config::Schema<Config> s;
  declare_top(s);
  declare_input(s);
  declare_targets_and_robot(s);
  declare_segmentation(s);
  declare_skeleton_and_reach(s);
  declare_planner_and_export(s);
  for (const auto& spec : s.specs())
    for (const auto& stage : spec.stages)
      if (std::find(kStageNames.begin(), kStageNames.end(), stage) == kStageNames.end())
        throw_internal("parameter " + spec.key + " names stage '" + stage + "', which does not exist");
  return s;
}

bool given_under(const config::Provenance& p, const std::string& prefix) {
  for (const auto& k : p.given)
    if (k == prefix || k.rfind(prefix + ".", 0) == 0) return true;
  return false;
}

}  // namespace

const config::Schema<Config>& schema() {
  static const config::Schema<Config> s = declare_all();
  return s;
}

LoadedConfig load_config(const std::optional<std::filesystem::path>& file, const cli::Overrides& overrides,
                         bool require_input) {
  LoadedConfig out;
  const auto& sc = schema();
  if (file) {
    out.file = std::filesystem::absolute(*file);
    const YAML::Node doc = config::load_yaml_file(out.file);
    sc.apply_yaml(out.config, doc, file->string(), out.file.parent_path(), out.provenance);
    if (!given_under(out.provenance, "workspace"))
      throw_usage("config '" + file->string() + "': key 'workspace' is required (the folder this run writes)");
  } else {
    out.config.workspace = std::filesystem::absolute(out.config.workspace).string();
  }
  for (const auto& [key, text] : overrides) sc.apply_override(out.config, key, text, out.provenance);
  // Exactly one input.
  const bool ct = out.config.input.ct.has_value();
  const bool masks = given_under(out.provenance, "input.masks");
  const bool phantom = given_under(out.provenance, "input.phantom");
  const int n = int(ct) + int(masks) + int(phantom);
  const std::string where = file ? "config '" + file->string() + "'" : "command line";
  if (n > 1) throw_usage(where + ": give exactly one of input.ct, input.masks and input.phantom, not several");
  if (require_input && n == 0) throw_usage(where + ": give one of input.ct, input.masks or input.phantom");
  out.mode = ct ? InputMode::ct : masks ? InputMode::masks : phantom ? InputMode::phantom : InputMode::none;
  if (masks && !out.config.input.masks.airways)
    throw_usage(where + ": input.masks needs at least 'airways' (and normally 'lung' and 'vessels')");
  // The workspace: a folder of its own, never the file system's root, never a file.
  {
    const std::filesystem::path ws = std::filesystem::absolute(out.config.workspace).lexically_normal();
    if (ws == ws.root_path() || ws.relative_path().empty())
      throw_usage(where + ": workspace '" + out.config.workspace +
                  "' is the file system's root; give a folder of its own");
    std::error_code ec;
    if (std::filesystem::exists(ws, ec) && !std::filesystem::is_directory(ws, ec))
      throw_usage(where + ": workspace '" + out.config.workspace + "' exists and is not a folder");
  }
  if (out.config.segmentation.airway_start_threshold_hu > out.config.segmentation.airway_max_threshold_hu)
    throw_usage(where + ": segmentation.airway.start_threshold_hu must not exceed max_threshold_hu");
  if (out.config.segmentation.vesselness_min_scale_mm > out.config.segmentation.vesselness_max_scale_mm)
    throw_usage(where + ": segmentation.vessels.min_scale_mm must not exceed max_scale_mm");
  if (out.config.segmentation.fissure_min_scale_mm > out.config.segmentation.fissure_max_scale_mm)
    throw_usage(where + ": segmentation.lobes.min_scale_mm must not exceed max_scale_mm");
  check_robot(out.config.robot, where);
  const bool needle_only = out.config.planner.planner == planner::PlannerKind::needle_only;
  if (needle_only && !out.config.planner.start_pose)
    throw_usage(where + ": planner.planner needle_only needs planner.start_pose (--start-pose FILE)");
  if (!needle_only && out.config.planner.start_pose)
    throw_usage(where + ": planner.start_pose is for planner.planner needle_only (--needle-only) alone");
  if (out.config.planner.cost == planner::CostKind::margin && out.config.planner.margin_time_limit_s <= 0)
    throw_usage(where + ": planner.cost margin weighs each plan by its robustness margin, which " +
                "planner.margin_time_limit 0 turns off; give it time (the default is 1 s)");
  if (!needle_only && out.config.planner.goal_tolerance_mm > 0)
    throw_usage(where + ": planner.goal_tolerance_mm is for planner.planner needle_only (--needle-only) alone");
  return out;
}

void check_robot(const RobotSettings& rb, const std::string& where) {
  if (rb.bronchoscope_min_radius_mm < 0.5 * rb.bronchoscope_diameter_mm)
    throw_usage(where + ": robot.bronchoscope_min_radius_mm " + message_number(rb.bronchoscope_min_radius_mm) +
                " is below the bronchoscope's radius (" + message_number(0.5 * rb.bronchoscope_diameter_mm) +
                " mm, half robot.bronchoscope_diameter_mm); no scope bends tighter than its own radius");
}

}  // namespace lungplan::pipeline
