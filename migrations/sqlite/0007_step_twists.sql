-- The body-frame twist each command carried (`linear_x`, `linear_y`, `angular_z`: what the base
-- executed), beside its world-frame `vx`, `vy`; NULL for steps stored before commands had one.
ALTER TABLE steps ADD COLUMN linear_x REAL;
ALTER TABLE steps ADD COLUMN linear_y REAL;
ALTER TABLE steps ADD COLUMN angular_z REAL;
