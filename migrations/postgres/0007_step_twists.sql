-- The body-frame twist each command carried (migrations/sqlite/0007_step_twists.sql says more).
ALTER TABLE steps ADD COLUMN linear_x DOUBLE PRECISION;
ALTER TABLE steps ADD COLUMN linear_y DOUBLE PRECISION;
ALTER TABLE steps ADD COLUMN angular_z DOUBLE PRECISION;
