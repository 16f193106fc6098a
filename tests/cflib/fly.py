"""Bitcraze's cflib against `cfbridge sim-server` over UDP.

Usage: python fly.py udp://127.0.0.1:PORT

Connects (link check, TOCs, every param value), reads and writes params, logs the state
estimate at 100 Hz, takes off to 0.5 m with the high-level commander, lands, and prints one
line per check. Exits 0 when every check passes, 1 when one fails, 2 on a timeout (cflib has
no timeouts of its own over UDP).
"""
import os
import sys
import threading
import time

import cflib.crtp
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.crazyflie.syncLogger import SyncLogger


def watchdog(seconds):
    def expire():
        print("TIMEOUT", flush=True)
        os._exit(2)

    t = threading.Timer(seconds, expire)
    t.daemon = True
    t.start()
    return t


def check(ok, what):
    print(("ok   " if ok else "FAIL ") + what, flush=True)
    if not ok:
        os._exit(1)


def main(uri):
    cflib.crtp.init_drivers()
    dog = watchdog(60)
    cf = Crazyflie(rw_cache=None)
    with SyncCrazyflie(uri, cf=cf) as scf:
        scf.wait_for_params()
        check(cf.platform.get_protocol_version() == 12, "protocol version 12")
        check(len(cf.log.toc.toc) > 5, "log TOC read")
        check(len(cf.param.toc.toc) > 5, "param TOC read")
        check(cf.param.get_value("stabilizer.estimator") == "2", "estimator is Kalman")
        cf.param.set_value("hlCommander.vtoff", 0.6)
        time.sleep(0.3)
        check(abs(float(cf.param.get_value("hlCommander.vtoff")) - 0.6) < 1e-6, "param written and echoed")

        lg = LogConfig(name="pos", period_in_ms=10)
        for v in ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z"):
            lg.add_variable(v, "float")
        with SyncLogger(scf, lg) as logger:
            stamps = []
            for ts, data, _ in logger:
                stamps.append(ts)
                if len(stamps) == 20:
                    break
            gaps = [b - a for a, b in zip(stamps, stamps[1:])]
            check(all(g == 10 for g in gaps), "log at 100 Hz: %s" % sorted(set(gaps)))

            cf.high_level_commander.takeoff(0.5, 2.0)
            top = 0.0
            end = time.time() + 3.0
            for ts, data, _ in logger:
                top = data["stateEstimate.z"]
                if time.time() > end:
                    break
            check(abs(top - 0.5) < 0.05, "took off to 0.5 m (z = %.3f)" % top)

            cf.high_level_commander.land(0.0, 2.0)
            end = time.time() + 2.5
            low = top
            for ts, data, _ in logger:
                low = data["stateEstimate.z"]
                if time.time() > end:
                    break
            check(low < 0.05, "landed (z = %.3f)" % low)
            cf.high_level_commander.stop()
    dog.cancel()
    print("all checks passed", flush=True)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "udp://127.0.0.1:19850")
