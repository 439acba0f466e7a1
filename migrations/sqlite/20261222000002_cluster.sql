-- Several servers on one database: each server's registration and heartbeat, and which server
-- holds each robot's lease (its filter runs there). Times are UNIX epoch nanoseconds of the
-- servers' clocks (kept within a second of each other by NTP).
CREATE TABLE servers (
    id           TEXT PRIMARY KEY NOT NULL,
    -- Where the server says it runs (host name, gRPC address), for people.
    name         TEXT NOT NULL,
    grpc_addr    TEXT NOT NULL,
    -- PostgreSQL: the session advisory lock the server holds while it lives; NULL on SQLite.
    lock_key     INTEGER,
    started_ns   INTEGER NOT NULL,
    heartbeat_ns INTEGER NOT NULL,
    -- Set when the server stopped cleanly or another server found it dead.
    stopped_ns   INTEGER
) STRICT;

CREATE TABLE robot_leases (
    robot_id    TEXT PRIMARY KEY NOT NULL REFERENCES robots(id) ON DELETE CASCADE,
    owner       TEXT NOT NULL,
    expires_ns  INTEGER NOT NULL,
    acquired_ns INTEGER NOT NULL,
    -- Grows each time the lease changes hands.
    epoch       INTEGER NOT NULL
) STRICT;
CREATE INDEX robot_leases_owner ON robot_leases (owner);
