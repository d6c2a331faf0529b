# A controller's acceleration request for one vehicle and one step.
# Published by the controller node on /vehicles/<vehicle_id>/cmd_accel.

builtin_interfaces/Time stamp   # sim time of the state this command answers
uint64 step                     # step number of the VehicleState this answers (echoed)
uint64 episode_id               # episode_id of the VehicleState this answers (echoed): the
                                # bridge rejects a command of another episode (another graph,
                                # a replayed bag, a hand-published message)
string vehicle_id               # vehicle this command is for; must match the topic
float64 accel                   # requested acceleration (m/s^2); the bridge clips it to the
                                # vehicle's actuator limits and rejects non-finite values
string controller               # name of the model that produced it, e.g. "idm", "bcm_dlrl"
bool shield_active              # true: the safety shield replaced the model's command; the
                                # bridge then allows braking down to the emergency limit
bool model_failed false         # true: the model raised (or gave a non-finite value) on this
                                # state; accel is NaN and SUMO's model drives the vehicle this
                                # step (a fallback step, counted in the snapshot's model_errors)
uint32 dropped_inputs 0         # messages this controller node dropped since its previous
                                # command: undecodable, non-finite or out-of-range fields,
                                # another vehicle's id on the topic (summed by the bridge)
