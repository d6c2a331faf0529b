# Every vehicle in the simulation at one step, with what was commanded and applied.
# Published by the bridge on /traffic/snapshot once per step, after the step's commands
# were applied (the states are those the commands answered, i.e. at step `step`).
# The arrays commanded_accel .. shield_active are parallel to `vehicles`.

builtin_interfaces/Time stamp          # sim time of step `step`
uint64 step                            # step number k
uint64 episode_id                      # the bridge's episode (one graph run)
float64 dt                             # step length (s)

VehicleState[] vehicles                # all vehicles, humans included, at step k
bool[] controllable                    # true where the vehicle is driven by an external controller
float64[] commanded_accel              # acceleration the controller asked for (m/s^2); NaN if none
float64[] applied_accel                # acceleration actually applied over step k -> k+1 (m/s^2)
string[] controller                    # model that produced the command ("sumo" for SUMO's own model)
bool[] fallback                        # true where SUMO's own model drove a controllable vehicle
                                       # because no valid command arrived in time
bool[] clipped                         # true where the command was clipped to the actuator limits
bool[] shield_active                   # true where a safety filter overrode the command

uint32 rejected_commands              # commands rejected this step (non-finite, unknown vehicle,
                                       # future step)
uint32 late_commands                   # commands for an earlier step that arrived too late and
                                       # were discarded this step
uint32 foreign_commands                # commands of another episode (another graph, a replayed
                                       # bag, a hand-published message) rejected this step
uint32 malformed_commands              # messages on the command topics that were not an
                                       # AccelCommand (undecodable), dropped this step
uint32 model_errors                    # commands this step whose model failed (model_failed):
                                       # SUMO's model drove those vehicles
uint32 controller_dropped_inputs       # inputs the controller nodes dropped, as reported by the
                                       # commands (dropped_inputs) that arrived this step

string[] collision_colliders           # vehicles that started a collision during this step
string[] collision_victims             # the vehicle each collider ran into (parallel array)
