-- The camera tilt a robot's server learned from its fixes (`locate::tilt`), as JSON, kept with its
-- last pose so a restart continues with it; NULL: none learned (or self-calibration off).
ALTER TABLE robot_last_pose ADD COLUMN camera_tilt TEXT;
