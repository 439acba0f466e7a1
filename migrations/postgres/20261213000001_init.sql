-- Asterism schema, version 1 (PostgreSQL). Units: metres, radians; times are UNIX epoch
-- nanoseconds (BIGINT) unless the column says otherwise. Same tables and columns as
-- migrations/sqlite/20261213000001_init.sql; identifiers compare bytewise (COLLATE "C"), as in
-- SQLite, whatever the database's locale.

-- Landmark maps. `palette` is a JSON array of colour names; `version` grows on
-- every change so running filters can tell a map was edited.
CREATE TABLE maps (
    id               TEXT COLLATE "C" PRIMARY KEY NOT NULL,
    name             TEXT COLLATE "C" NOT NULL,
    palette          TEXT NOT NULL,
    max_led_spread_m DOUBLE PRECISION NOT NULL,
    version          BIGINT NOT NULL DEFAULT 1,
    created_ns       BIGINT NOT NULL,
    updated_ns       BIGINT NOT NULL
);

-- A landmark (an SCL cluster) of one map; `ordinal` keeps the document order.
CREATE TABLE landmarks (
    map_id  TEXT COLLATE "C" NOT NULL REFERENCES maps(id) ON DELETE CASCADE,
    id      TEXT COLLATE "C" NOT NULL,
    ordinal BIGINT NOT NULL,
    PRIMARY KEY (map_id, id)
);

-- The LEDs of a landmark: colour name from the map palette and position in the
-- map frame (metres; z is the height above the floor).
CREATE TABLE leds (
    map_id      TEXT COLLATE "C" NOT NULL,
    landmark_id TEXT COLLATE "C" NOT NULL,
    ordinal     BIGINT NOT NULL,
    colour      TEXT COLLATE "C" NOT NULL,
    x           DOUBLE PRECISION NOT NULL,
    y           DOUBLE PRECISION NOT NULL,
    z           DOUBLE PRECISION NOT NULL,
    PRIMARY KEY (map_id, landmark_id, ordinal),
    FOREIGN KEY (map_id, landmark_id) REFERENCES landmarks(map_id, id) ON DELETE CASCADE
);

-- Registered robots. Only a SHA-256 hash of the robot's token is kept.
CREATE TABLE robots (
    id         TEXT COLLATE "C" PRIMARY KEY NOT NULL,
    name       TEXT COLLATE "C" NOT NULL,
    map_id     TEXT COLLATE "C" NOT NULL REFERENCES maps(id),
    token_hash TEXT COLLATE "C" NOT NULL UNIQUE,
    created_ns BIGINT NOT NULL
);

-- The latest pose of each robot, restored when the server starts.
-- `covariance` is a JSON array of 9 numbers (x, y, θ row-major).
CREATE TABLE robot_last_pose (
    robot_id       TEXT COLLATE "C" PRIMARY KEY NOT NULL REFERENCES robots(id) ON DELETE CASCADE,
    map_id         TEXT COLLATE "C" NOT NULL,
    x              DOUBLE PRECISION NOT NULL,
    y              DOUBLE PRECISION NOT NULL,
    theta          DOUBLE PRECISION NOT NULL,
    covariance     TEXT NOT NULL,
    stamp_ns       BIGINT NOT NULL,
    status         TEXT COLLATE "C" NOT NULL,
    last_fix_ns    BIGINT,
    -- The edge session's state (see the SQLite migration): JSON, NULL before the first observation.
    link_state     TEXT
);

-- Pose history, written in batches; old rows are pruned by the retention setting. `rowid`
-- orders rows of one stamp by insertion, as SQLite's implicit rowid does.
CREATE TABLE pose_history (
    rowid      BIGINT GENERATED ALWAYS AS IDENTITY,
    robot_id   TEXT COLLATE "C" NOT NULL REFERENCES robots(id) ON DELETE CASCADE,
    stamp_ns   BIGINT NOT NULL,
    map_id     TEXT COLLATE "C" NOT NULL,
    x          DOUBLE PRECISION NOT NULL,
    y          DOUBLE PRECISION NOT NULL,
    theta      DOUBLE PRECISION NOT NULL,
    covariance TEXT NOT NULL,
    status     TEXT COLLATE "C" NOT NULL
);
CREATE INDEX pose_history_robot_stamp ON pose_history (robot_id, stamp_ns, rowid);
CREATE INDEX pose_history_stamp ON pose_history (stamp_ns);

-- REST API keys. Only a SHA-256 hash of each key is kept.
CREATE TABLE api_keys (
    id         TEXT COLLATE "C" PRIMARY KEY NOT NULL,
    role       TEXT COLLATE "C" NOT NULL CHECK (role IN ('admin', 'viewer')),
    key_hash   TEXT COLLATE "C" NOT NULL UNIQUE,
    created_ns BIGINT NOT NULL
);
