-- The robot's kinematics and the limits its commands keep, as JSON (`crowdsim::Kinematics`); NULL
-- for a holonomic robot with the default limits, which is what every earlier episode drove.
ALTER TABLE episodes ADD COLUMN kinematics TEXT;
