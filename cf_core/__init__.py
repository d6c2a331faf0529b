"""The shared core: declared parameters and their errors, the vehicle-state contract, the
vehicle types, the scripted leader's profiles and the controllers' common settings
(``ControlSettings``). Both the world (``sumo_bridge``) and the science (``policies``)
import it; it imports neither, nor ROS."""
