"""UR controller emulator: a stand-in for a UR e-Series controller that the real ``ur_rtde`` client talks to."""
