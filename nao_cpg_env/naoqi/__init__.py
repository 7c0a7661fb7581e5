"""Running a genome on a real NAO through NAOqi, recording a reference from it, and a fake NAOqi.

- :mod:`.keys`: NAOqi's names (ALMemory keys, postures, events) and its leg-joint sign conventions;
- :mod:`.safety`: joint ranges with a margin, velocity limits, stop conditions;
- :mod:`.senders`: ALMotion (default) or DCM command senders;
- :mod:`.session`: connecting (``qi``, optional), reading the sensors, the clock;
- :mod:`.deploy`: command stream, sim-first check, the run on the robot with its stop paths;
- :mod:`.record`: NAOqi's own walk (the paper's parameters) recorded as a reference CSV;
- :mod:`.fake`: a fake NAOqi session with our MuJoCo model behind it (tests, rehearsals).

Nothing here imports ``qi`` at module level: everything but :func:`.session.connect` runs without it.
See docs/deploy.md.
"""
