# Both hands' trajectories over one sliding window, imputed by the uncertainty-aware MAE ensemble.
# Arrays are flat and row-major so that the message records, echoes and plots without custom code:
#   element (t, h, d) of a "T x 2 x D" array is at index (t * 2 + h) * D + d,
#   t = frame (0 = oldest), h = hand (0 = left, 1 = right), d = hand dimension (see dimension_names).

# stamp: stamp of the newest frame in the window. frame_id: world frame of every position.
std_msgs/Header header

# The T frame stamps of the window, oldest first (T = window length, fewer while the window fills).
builtin_interfaces/Time[] stamps

# Layout of one hand's vector, so a consumer decodes it without guessing.
# representation is "position_rot6d" (D = 9: x y z in metres, then the first two columns of the wrist
# rotation matrix in the world frame) or "position" (D = 3: wrist x y z in metres).
string representation
uint32 hand_dimensions
string[] dimension_names

# Number of ensemble members (M) behind the variances.
uint32 ensemble_size

# T x 2 x D: ensemble mean of the predicted means (metres for positions, unitless for 6D rotation).
float32[] mean
# T x 2 x D: aleatoric (data) variance, the mean of the members' predicted variances (m^2 for positions).
float32[] aleatoric_variance
# T x 2 x D: epistemic (model) variance, the variance of the members' means (m^2 for positions).
# Total predictive variance = aleatoric_variance + epistemic_variance.
float32[] epistemic_variance

# T x 2: true where the hand was observed in that frame (an input), false where it was imputed.
bool[] observed
