-- Survey sessions: robots' raw detections recorded while they drive a site, the map estimated
-- from them as a proposal, and the map versions that applying a proposal (or any map change)
-- leaves behind.
CREATE TABLE surveys (
    id               TEXT PRIMARY KEY,
    map_id           TEXT NOT NULL REFERENCES maps(id) ON DELETE CASCADE,
    -- recording | solved | failed | applied
    status           TEXT NOT NULL,
    -- JSON array of the map's landmark ids whose positions anchor the survey.
    reference_ids    TEXT NOT NULL,
    ceiling_height_m REAL,
    created_ns       INTEGER NOT NULL,
    updated_ns       INTEGER NOT NULL,
    -- The estimate (JSON) once solved, or why it failed.
    result           TEXT,
    error            TEXT
);
CREATE INDEX surveys_by_map ON surveys (map_id, created_ns);

-- One camera frame of a surveying robot: cumulative odometry, camera offset and the LEDs seen,
-- as JSON [[colour, bearing_x, bearing_y, bearing_z, sigma_rad], ...].
CREATE TABLE survey_frames (
    survey_id  TEXT NOT NULL REFERENCES surveys(id) ON DELETE CASCADE,
    robot_id   TEXT NOT NULL,
    capture_ns INTEGER NOT NULL,
    odom_x     REAL NOT NULL,
    odom_y     REAL NOT NULL,
    odom_theta REAL NOT NULL,
    camera_x   REAL NOT NULL,
    camera_y   REAL NOT NULL,
    camera_z   REAL NOT NULL,
    leds       TEXT NOT NULL,
    PRIMARY KEY (survey_id, robot_id, capture_ns)
);

-- Earlier versions of map documents, kept when a survey's proposal replaces a map.
CREATE TABLE map_versions (
    map_id   TEXT NOT NULL REFERENCES maps(id) ON DELETE CASCADE,
    version  INTEGER NOT NULL,
    document TEXT NOT NULL,
    saved_ns INTEGER NOT NULL,
    PRIMARY KEY (map_id, version)
);
