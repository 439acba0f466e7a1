-- Surveys solved while several servers record them (PostgreSQL; same table as
-- migrations/sqlite/20261222000003_survey_flushes.sql): solving sets a survey's status to
-- `solving` (statuses: recording | solving | solved | failed | applied), and each other server,
-- once it has stopped recording the survey and stored the frames it still held, says so here.
-- The solving server reads the frames after every live server has.
CREATE TABLE survey_flushes (
    survey_id TEXT COLLATE "C" NOT NULL REFERENCES surveys(id) ON DELETE CASCADE,
    server_id TEXT COLLATE "C" NOT NULL,
    PRIMARY KEY (survey_id, server_id)
);
