# Issue 32's kill tests (sqlite_kill_test.sh, stations_test.sh): runs COMMAND and sends it
# SIGKILL the moment FILE exists (polled every 0.2 ms; a lens's result.json is the last output
# renamed into place before its history row is written). Prints "killed", or "finished RC" when
# the command ended first; gives up after 120 s.
#
# usage: python3 kill_when_file.py FILE COMMAND...
import os, signal, subprocess, sys, time
target, cmd = sys.argv[1], sys.argv[2:]
p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
end = time.time() + 120
while time.time() < end and p.poll() is None:
    if os.path.exists(target):
        os.kill(p.pid, signal.SIGKILL)
        break
    time.sleep(0.0002)
p.wait()
print("killed" if p.returncode == -signal.SIGKILL else "finished %d" % p.returncode)
