"""The keys of the mission state, in one place: what the env writes and the policies, planners,
replay and metrics read.

Per mission (batch size (B,)): the model's maps and the distance to the samples on the water
cells, the budget left, the step. Per agent (batch size (B, N), under ``"agents"``): positions,
the recent track, the move masks, the action values and actions.
"""

MU_KEY = "model_mu"  # (B, n_water) the model's mean
SIGMA_KEY = "model_sigma"  # (B, n_water) its standard deviation
GAP_KEY = "sample_gap"  # (B, n_water) distance in cells to the mission's nearest sample
BUDGET_KEY = "budget_left"  # (B, 1) fraction of the mission's steps still to go: 1 at the start, 0 at the end
STEP_KEY = "step"  # (B, 1) steps taken
NSOR_KEY = "nsor"  # (B, 1) the model's error so far
POSITION_KEY = ("agents", "position")  # (B, N, 2) cells now
TRACK_KEY = ("agents", "track")  # (B, N, L+1, 2) cells now and in the last L steps, most recent first
MASK_KEY = ("agents", "action_mask")  # (B, N, 8) moves that stay on water
MEASUREMENT_KEY = ("agents", "measurement")  # (B, N, 1) the value sampled at the position
FRAME_KEY = ("agents", "observation")  # (B, N, C, H, W) frames, drawn inside the policy, never stored
VALUE_KEY = ("agents", "action_value")  # (B, N, 8) action values or a planner's preferences
ACTION_KEY = ("agents", "action")  # (B, N) the move each agent makes
# Replayed transitions of a policy trained on many lakes (``observation.Renderer(bank=...)``):
LAKE_KEY = "lake"  # (M, 1) the transition's lake in the training lakes' ``RasterBank``
FLEET_KEY = "fleet"  # (M, 1) its mission's fleet size (the stored track is padded to the largest fleet)

__all__ = ["MU_KEY", "SIGMA_KEY", "GAP_KEY", "BUDGET_KEY", "STEP_KEY", "NSOR_KEY", "POSITION_KEY", "TRACK_KEY",
           "MASK_KEY", "MEASUREMENT_KEY", "FRAME_KEY", "VALUE_KEY", "ACTION_KEY", "LAKE_KEY", "FLEET_KEY"]
