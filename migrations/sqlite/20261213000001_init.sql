-- Asterism schema, version 1. Units: metres, radians; times are UNIX epoch
-- nanoseconds (INTEGER) unless the column says otherwise.

-- Landmark maps. `palette` is a JSON array of colour names; `version` grows on
-- every change so running filters can tell a map was edited.
CREATE TABLE maps (
    id               TEXT PRIMARY KEY NOT NULL,
    name             TEXT NOT NULL,
    palette          TEXT NOT NULL,
    max_led_spread_m REAL NOT NULL,
    version          INTEGER NOT NULL DEFAULT 1,
    created_ns       INTEGER NOT NULL,
    updated_ns       INTEGER NOT NULL
) STRICT;

-- A landmark (an SCL cluster) of one map; `ordinal` keeps the document order.
CREATE TABLE landmarks (
    map_id  TEXT NOT NULL REFERENCES maps(id) ON DELETE CASCADE,
    id      TEXT NOT NULL,
    ordinal INTEGER NOT NULL,
    PRIMARY KEY (map_id, id)
) STRICT;

-- The LEDs of a landmark: colour name from the map palette and position in the
-- map frame (metres; z is the height above the floor).
CREATE TABLE leds (
    map_id      TEXT NOT NULL,
    landmark_id TEXT NOT NULL,
    ordinal     INTEGER NOT NULL,
    colour      TEXT NOT NULL,
    x           REAL NOT NULL,
    y           REAL NOT NULL,
    z           REAL NOT NULL,
    PRIMARY KEY (map_id, landmark_id, ordinal),
    FOREIGN KEY (map_id, landmark_id) REFERENCES landmarks(map_id, id) ON DELETE CASCADE
) STRICT;

-- Registered robots. Only a SHA-256 hash of the robot's token is kept.
CREATE TABLE robots (
    id         TEXT PRIMARY KEY NOT NULL,
    name       TEXT NOT NULL,
    map_id     TEXT NOT NULL REFERENCES maps(id),
    token_hash TEXT NOT NULL UNIQUE,
    created_ns INTEGER NOT NULL
) STRICT;

-- The latest pose of each robot, restored when the server starts.
-- `covariance` is a JSON array of 9 numbers (x, y, θ row-major).
CREATE TABLE robot_last_pose (
    robot_id       TEXT PRIMARY KEY NOT NULL REFERENCES robots(id) ON DELETE CASCADE,
    map_id         TEXT NOT NULL,
    x              REAL NOT NULL,
    y              REAL NOT NULL,
    theta          REAL NOT NULL,
    covariance     TEXT NOT NULL,
    stamp_ns       INTEGER NOT NULL,
    status         TEXT NOT NULL,
    last_fix_ns    INTEGER,
    -- The edge session's state, so a reconnect after a restart loses no
    -- odometry: JSON {"session", "last_seq", "odom_stamp_ns", "odom": [x, y, θ],
    -- "odom_cov": [9 numbers]}; NULL before the first observation.
    link_state     TEXT
) STRICT;

-- Pose history, written in batches; old rows are pruned by the retention setting.
CREATE TABLE pose_history (
    robot_id   TEXT NOT NULL REFERENCES robots(id) ON DELETE CASCADE,
    stamp_ns   INTEGER NOT NULL,
    map_id     TEXT NOT NULL,
    x          REAL NOT NULL,
    y          REAL NOT NULL,
    theta      REAL NOT NULL,
    covariance TEXT NOT NULL,
    status     TEXT NOT NULL
) STRICT;
CREATE INDEX pose_history_robot_stamp ON pose_history (robot_id, stamp_ns);
CREATE INDEX pose_history_stamp ON pose_history (stamp_ns);

-- REST API keys. Only a SHA-256 hash of each key is kept.
CREATE TABLE api_keys (
    id         TEXT PRIMARY KEY NOT NULL,
    role       TEXT NOT NULL CHECK (role IN ('admin', 'viewer')),
    key_hash   TEXT NOT NULL UNIQUE,
    created_ns INTEGER NOT NULL
) STRICT;
