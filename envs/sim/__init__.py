"""The simulator: the road (Frenet frame), the traffic (IDM + MOBIL), the world's 0.02 s ticks, the sensors' scene."""
