# People label in a browser while training goes on: each round's pairs are queued on the
# local labelling service and whatever answers have arrived are learned from. docs/labelling.md
kind: web_async
web:
  host: 127.0.0.1
  port: 8765
  token: null
  timeout_s: 0
  db: null
  answers_per_pair: 1
