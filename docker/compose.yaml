# The distributed system on one host or several: a zenohd router (the official image), the
# simulated bus, one agent per module, the supervisor, the dashboard and the Foxglove bridge. From the
# repository root:
#   MRR_DASHBOARD_TOKEN=$(openssl rand -hex 16) docker compose -f docker/compose.yaml up --build
#   docker compose -f docker/compose.yaml run --rm status      # the supervisor's view
# Modules 1 and 2 in one host process instead of one each (docs/deployment.md says when):
#   docker compose -f docker/compose.yaml --profile host up --build --scale agent1=0 --scale agent2=0
# The dashboard (http://127.0.0.1:8080/?token=$MRR_DASHBOARD_TOKEN) and Foxglove (ws://127.0.0.1:8765) are
# published on the host's loopback only; inside its container each listens on every address, so the
# dashboard asks for the token, and the Foxglove protocol, which has none, stays behind the host's loopback.
name: mrr-fdi

x-mrr: &mrr
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: mrr-fdi:latest
  depends_on: [zenohd]
  restart: unless-stopped

services:
  zenohd:
    image: eclipse/zenoh:latest
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    ports: ["7447:7447"]
    restart: unless-stopped

  supervisor:
    <<: *mrr
    command: ["supervisor", "--connect", "tcp/zenohd:7447", "--expect", "1,2", "--events-file", "/data/events.jsonl"]
    volumes: ["mrr-data:/data"]

  agent1:
    <<: *mrr
    command: ["agent", "--module", "1", "--connect", "tcp/zenohd:7447"]

  agent2:
    <<: *mrr
    command: ["agent", "--module", "2", "--connect", "tcp/zenohd:7447"]

  agents:
    <<: *mrr
    profiles: [host]
    command: ["agent", "--module", "1,2", "--connect", "tcp/zenohd:7447"]

  sim:
    <<: *mrr
    command: ["sim", "--modules", "2", "--connect", "tcp/zenohd:7447"]

  dashboard:
    <<: *mrr
    command: ["dashboard", "--connect", "tcp/zenohd:7447", "--host", "0.0.0.0", "--port", "8080", "--role", "operator"]
    environment:
      MRR_DASHBOARD_TOKEN: ${MRR_DASHBOARD_TOKEN:?set MRR_DASHBOARD_TOKEN, the token the dashboard asks for}
    ports: ["127.0.0.1:8080:8080"]

  foxglove:
    <<: *mrr
    command: ["foxglove", "--connect", "tcp/zenohd:7447", "--host", "0.0.0.0", "--port", "8765"]
    ports: ["127.0.0.1:8765:8765"]

  status:
    <<: *mrr
    profiles: [tools]
    restart: "no"
    command: ["status", "--connect", "tcp/zenohd:7447"]

volumes:
  mrr-data:
