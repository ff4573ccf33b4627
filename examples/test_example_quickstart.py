# test_my_flight.py: run with `python -m pytest test_my_flight.py`
def test_hover_in_wind_and_land_back_home(quadsitl_vehicle):
    v = quadsitl_vehicle(seed=3, wind_m_s=(2.0, 0.0, 0.0))   # 2 m/s, blowing north
    v.arm()                      # waits for the pre-arm checks (estimator converged)
    v.takeoff(5.0)
    v.wait_until(lambda s: s.relative_alt_m > 4.5, sim_s=30, what="climb to 4.5 m")
    v.run_for(10.0)              # simulated seconds: the same on any machine
    v.land()
    v.wait_until(lambda s: s.landed and not s.armed, sim_s=60, what="land and disarm")
    assert v.distance_from_home_m() < 1.0
