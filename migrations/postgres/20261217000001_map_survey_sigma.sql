-- A map's own LED survey error (one-σ per axis, metres); NULL keeps the server's
-- `[filter] fix_survey_sigma_m`.
ALTER TABLE maps ADD COLUMN survey_sigma_m DOUBLE PRECISION;
