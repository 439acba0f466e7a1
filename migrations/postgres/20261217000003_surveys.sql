-- Survey sessions (PostgreSQL; same tables as migrations/sqlite/20261217000003_surveys.sql):
-- robots' raw detections recorded while they drive a site, the map estimated from them as a
-- proposal, and the map versions that applying a proposal leaves behind.
CREATE TABLE surveys (
    id               TEXT COLLATE "C" PRIMARY KEY,
    map_id           TEXT COLLATE "C" NOT NULL REFERENCES maps(id) ON DELETE CASCADE,
    -- recording | solved | failed | applied
    status           TEXT COLLATE "C" NOT NULL,
    -- JSON array of the map's landmark ids whose positions anchor the survey.
    reference_ids    TEXT NOT NULL,
    ceiling_height_m DOUBLE PRECISION,
    created_ns       BIGINT NOT NULL,
    updated_ns       BIGINT NOT NULL,
    -- The estimate (JSON) once solved, or why it failed.
    result           TEXT,
    error            TEXT
);
CREATE INDEX surveys_by_map ON surveys (map_id, created_ns);

-- One camera frame of a surveying robot: cumulative odometry, camera offset and the LEDs seen,
-- as JSON [[colour, bearing_x, bearing_y, bearing_z, sigma_rad], ...].
CREATE TABLE survey_frames (
    survey_id  TEXT COLLATE "C" NOT NULL REFERENCES surveys(id) ON DELETE CASCADE,
    robot_id   TEXT COLLATE "C" NOT NULL,
    capture_ns BIGINT NOT NULL,
    odom_x     DOUBLE PRECISION NOT NULL,
    odom_y     DOUBLE PRECISION NOT NULL,
    odom_theta DOUBLE PRECISION NOT NULL,
    camera_x   DOUBLE PRECISION NOT NULL,
    camera_y   DOUBLE PRECISION NOT NULL,
    camera_z   DOUBLE PRECISION NOT NULL,
    leds       TEXT NOT NULL,
    PRIMARY KEY (survey_id, robot_id, capture_ns)
);

-- Earlier versions of map documents, kept when a survey's proposal replaces a map.
CREATE TABLE map_versions (
    map_id   TEXT COLLATE "C" NOT NULL REFERENCES maps(id) ON DELETE CASCADE,
    version  BIGINT NOT NULL,
    document TEXT NOT NULL,
    saved_ns BIGINT NOT NULL,
    PRIMARY KEY (map_id, version)
);
