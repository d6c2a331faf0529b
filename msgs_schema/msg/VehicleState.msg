# What one vehicle sees of itself and its two neighbours at one simulation step.
# Published by the bridge on /vehicles/<vehicle_id>/state; all distances in metres,
# speeds in m/s, accelerations in m/s^2, measured along the lane.

builtin_interfaces/Time stamp   # simulation time of this step (sim time, /clock)
uint64 step                     # simulation step number k (0 at reset); commands echo it
uint64 episode_id               # the bridge's episode (one graph run); commands echo it
string vehicle_id               # SUMO vehicle id, e.g. "av_0"

float64 position                # odometer: distance driven since insertion (m)
float64 speed                   # current speed v (m/s), >= 0
float64 accel                   # acceleration applied over the previous step (m/s^2)
float64 length                  # vehicle length (m)
float64 speed_limit             # target speed v_t: maximum speed of the current lane (m/s)

bool has_leader                 # false: no vehicle ahead within sensing range; leader_* are 0
string leader_id                # SUMO id of the vehicle ahead ("" without leader)
float64 leader_gap              # bumper-to-bumper clearance to the leader (m)
float64 leader_speed            # leader speed (m/s)
float64 leader_length           # leader length (m)

bool has_follower               # false: no vehicle behind within sensing range; follower_* are 0
string follower_id              # SUMO id of the vehicle behind ("" without follower)
float64 follower_gap            # bumper-to-bumper clearance from the follower to this vehicle (m)
float64 follower_speed          # follower speed (m/s)
