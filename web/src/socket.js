// The WebSocket to `astrodog serve`: one per page, reconnecting with backoff; messages
// go to the handlers given to connect().
import { app, setStatus } from './app.js';

export function send(msg) {
  if (app.ws && app.ws.readyState === WebSocket.OPEN) app.ws.send(JSON.stringify(msg));
}

let backoff = 500;

/** Opens the socket; `handlers[type](msg)` is called for each message, `onClose()` on loss. */
export function connect(handlers, onClose) {
  const url = `${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}/ws`;
  const ws = new WebSocket(url);
  app.ws = ws;
  ws.onopen = () => {
    app.connected = true;
    backoff = 500;
    setStatus('connected', 'ok');
  };
  ws.onmessage = (ev) => {
    let msg;
    try {
      msg = JSON.parse(ev.data);
    } catch {
      return;
    }
    // frames come in batches (one message per 16 ms at most), each a frame message
    if (msg.type === 'frames') {
      for (const f of msg.frames) handlers.frame(f);
      return;
    }
    const h = handlers[msg.type];
    if (h) h(msg);
  };
  ws.onclose = () => {
    app.connected = false;
    setStatus('disconnected · retrying', 'bad');
    onClose();
    setTimeout(() => connect(handlers, onClose), backoff);
    backoff = Math.min(backoff * 2, 5000);
  };
}
