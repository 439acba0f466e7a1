-- Asterism schema, version 2: place recognition (rooms). Times are UNIX epoch
-- nanoseconds.

-- Vocabularies of visual words: hierarchical k-means trees trained on the
-- server from uploaded descriptors and downloaded by the edge. `document` is
-- the tree as JSON (places::Vocabulary).
CREATE TABLE vocabularies (
    id         TEXT PRIMARY KEY NOT NULL,
    document   TEXT NOT NULL,
    created_ns INTEGER NOT NULL
) STRICT;

-- Places (rooms) of a map: a name, the landmarks they contain (JSON array of
-- landmark ids) and the map region (JSON polygon [[x, y], …] in metres, or
-- NULL).
CREATE TABLE places (
    map_id     TEXT NOT NULL REFERENCES maps(id) ON DELETE CASCADE,
    id         TEXT NOT NULL,
    name       TEXT NOT NULL,
    landmarks  TEXT NOT NULL,
    region     TEXT,
    created_ns INTEGER NOT NULL,
    updated_ns INTEGER NOT NULL,
    PRIMARY KEY (map_id, id)
) STRICT;

-- Undirected adjacency between places of one map, stored with a < b.
CREATE TABLE place_adjacency (
    map_id TEXT NOT NULL,
    a      TEXT NOT NULL,
    b      TEXT NOT NULL,
    PRIMARY KEY (map_id, a, b),
    CHECK (a < b),
    FOREIGN KEY (map_id, a) REFERENCES places(map_id, id) ON DELETE CASCADE,
    FOREIGN KEY (map_id, b) REFERENCES places(map_id, id) ON DELETE CASCADE
) STRICT;

-- Training samples of a place: the visual-word counts of one observation
-- (JSON object {"word": count}) in one vocabulary.
CREATE TABLE place_samples (
    id            INTEGER PRIMARY KEY AUTOINCREMENT,
    map_id        TEXT NOT NULL,
    place_id      TEXT NOT NULL,
    vocabulary_id TEXT NOT NULL REFERENCES vocabularies(id) ON DELETE CASCADE,
    counts        TEXT NOT NULL,
    created_ns    INTEGER NOT NULL,
    FOREIGN KEY (map_id, place_id) REFERENCES places(map_id, id) ON DELETE CASCADE
) STRICT;
CREATE INDEX place_samples_place ON place_samples (map_id, place_id);
