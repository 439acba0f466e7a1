-- One row that `/readyz` rewrites: the server is ready only while the database takes writes.
CREATE TABLE readiness (
    id BIGINT PRIMARY KEY CHECK (id = 1),
    checked_ns BIGINT NOT NULL
);
