# The distributed system on one host or several: a zenohd router (the official image), the
# simulated bus, one agent per module and the supervisor. From the repository root:
#   docker compose -f docker/compose.yaml up --build
#   docker compose -f docker/compose.yaml run --rm status      # the supervisor's view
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

  sim:
    <<: *mrr
    command: ["sim", "--modules", "2", "--connect", "tcp/zenohd:7447"]

  status:
    <<: *mrr
    profiles: [tools]
    restart: "no"
    command: ["status", "--connect", "tcp/zenohd:7447"]

volumes:
  mrr-data:
