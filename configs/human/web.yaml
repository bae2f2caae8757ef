# People label in a browser: each query round goes to the local labelling service and the
# recipe waits for the answers (up to human.web.timeout_s). See docs/labelling.md.
#   python recipes/eps_sac.py domain=d1 human=web human.web.port=8765
kind: web
web:
  host: 127.0.0.1
  port: 8765
  token: null
  timeout_s: 600
  db: null
  answers_per_pair: 1
