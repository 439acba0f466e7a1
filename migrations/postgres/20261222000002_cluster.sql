-- Several servers on one database: each server's registration and heartbeat, and which server
-- holds each robot's lease (its filter runs there). Times are UNIX epoch nanoseconds of the
-- servers' clocks (kept within a second of each other by NTP).
CREATE TABLE servers (
    id           TEXT COLLATE "C" PRIMARY KEY NOT NULL,
    -- Where the server says it runs (host name, gRPC address), for people.
    name         TEXT NOT NULL,
    grpc_addr    TEXT NOT NULL,
    -- PostgreSQL: the session advisory lock the server holds while it lives; NULL on SQLite.
    lock_key     BIGINT,
    started_ns   BIGINT NOT NULL,
    heartbeat_ns BIGINT NOT NULL,
    -- Set when the server stopped cleanly or another server found it dead.
    stopped_ns   BIGINT
);

CREATE TABLE robot_leases (
    robot_id    TEXT COLLATE "C" PRIMARY KEY NOT NULL REFERENCES robots(id) ON DELETE CASCADE,
    owner       TEXT COLLATE "C" NOT NULL,
    expires_ns  BIGINT NOT NULL,
    acquired_ns BIGINT NOT NULL,
    -- Grows each time the lease changes hands.
    epoch       BIGINT NOT NULL
);
CREATE INDEX robot_leases_owner ON robot_leases (owner);
