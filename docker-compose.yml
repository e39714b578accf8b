# Multi-machine demo: a Zenoh router, the paper's subsystems A and B as two suppliers' services, and the
# coordinator (BCC), each in its own container. Results land in ./runs/fig6a/:
#   docker compose up --build --exit-code-from coordinator
# The router and the services serve until they are stopped; --exit-code-from coordinator stops them when
# the coordinator's run ends and exits with its exit code (the coordinator is the first to exit: it does
# not tell the services to stop). Every container reaches the others only through the router; the run id
# "demo" scopes all keys.
services:
  router:
    build: .
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]

  supplier-a:
    build: .
    command: ["serve", "services/paper_a.py:SubsystemA", "--name", "A", "--run", "demo",
              "--mode", "client", "--connect", "tcp/router:7447", "--router-wait", "60"]
    depends_on: [router]

  supplier-b:
    build: .
    command: ["serve", "services/paper_b.py:SubsystemB", "--name", "B", "--run", "demo",
              "--mode", "client", "--connect", "tcp/router:7447", "--router-wait", "60"]
    depends_on: [router]

  coordinator:
    build: .
    command: ["coordinate", "examples/paper/fig6a.toml", "--run", "demo",
              "--mode", "client", "--connect", "tcp/router:7447", "--router-wait", "60",
              "--wait", "60", "--out", "/runs/fig6a"]
    volumes: ["./runs:/runs"]
    depends_on: [router, supplier-a, supplier-b]
