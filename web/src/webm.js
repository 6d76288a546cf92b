// WebM, the little of it the page needs: a muxer for one VP8 track of encoded frames
// (from WebCodecs), and a reader that lists a file's video track and its frames (to
// check a recording, and to decode it again). No DOM: node can import it too.

const enc = new TextEncoder();

/** EBML variable-length size in 8 bytes (always valid, simplest to patch). */
function size8(n) {
  const b = new Uint8Array(8);
  b[0] = 0x01;
  let v = BigInt(n);
  for (let i = 7; i >= 1; i--) {
    b[i] = Number(v & 0xffn);
    v >>= 8n;
  }
  return b;
}

function idBytes(id) {
  const out = [];
  for (let v = id; v > 0; v = Math.floor(v / 256)) out.unshift(v & 0xff);
  return Uint8Array.from(out);
}

function uint(n) {
  const out = [];
  let v = Math.max(0, Math.floor(n));
  do {
    out.unshift(v & 0xff);
    v = Math.floor(v / 256);
  } while (v > 0);
  return Uint8Array.from(out);
}

function float64(x) {
  const b = new Uint8Array(8);
  new DataView(b.buffer).setFloat64(0, x);
  return b;
}

function concat(parts) {
  const n = parts.reduce((s, p) => s + p.length, 0);
  const out = new Uint8Array(n);
  let o = 0;
  for (const p of parts) {
    out.set(p, o);
    o += p.length;
  }
  return out;
}

function el(id, body) {
  const data = Array.isArray(body) ? concat(body) : body;
  return concat([idBytes(id), size8(data.length), data]);
}

/**
 * A WebM file of one VP8 video track. `chunks`: `{ key: bool, timestampUs, data:
 * Uint8Array }` in decode order; `durationUs`: the video's length.
 */
export function muxWebm({ width, height, chunks, durationUs, codec = 'V_VP8' }) {
  const header = el(0x1a45dfa3, [
    el(0x4286, uint(1)),
    el(0x42f7, uint(1)),
    el(0x42f2, uint(4)),
    el(0x42f3, uint(8)),
    el(0x4282, enc.encode('webm')),
    el(0x4287, uint(2)),
    el(0x4285, uint(2)),
  ]);
  const info = el(0x1549a966, [
    el(0x2ad7b1, uint(1000000)), // timestamps in ms
    el(0x4489, float64(durationUs / 1000)),
    el(0x4d80, enc.encode('astrodog')),
    el(0x5741, enc.encode('astrodog')),
  ]);
  const tracks = el(0x1654ae6b, [
    el(0xae, [
      el(0xd7, uint(1)),
      el(0x73c5, uint(1)),
      el(0x83, uint(1)),
      el(0x86, enc.encode(codec)),
      el(0xe0, [el(0xb0, uint(width)), el(0xba, uint(height))]),
    ]),
  ]);
  // a cluster per key frame (and before a block's offset would overflow 16 bits)
  const clusters = [];
  let blocks = [];
  let clusterMs = 0;
  const close = () => {
    if (blocks.length) clusters.push(el(0x1f43b675, [el(0xe7, uint(clusterMs)), ...blocks]));
    blocks = [];
  };
  for (const c of chunks) {
    const ms = Math.round(c.timestampUs / 1000);
    if (c.key || !blocks.length || ms - clusterMs > 30000) {
      close();
      clusterMs = ms;
    }
    const head = new Uint8Array(4);
    head[0] = 0x81; // track 1
    new DataView(head.buffer).setInt16(1, ms - clusterMs);
    head[3] = c.key ? 0x80 : 0x00;
    blocks.push(el(0xa3, concat([head, c.data])));
  }
  close();
  const segment = el(0x18538067, [info, tracks, ...clusters]);
  return concat([header, segment]);
}

// ---------- reading ----------
function readVint(b, o, keepMarker) {
  const first = b[o];
  if (first === undefined) return null;
  let len = 1;
  while (len <= 8 && !(first & (0x80 >> (len - 1)))) len++;
  if (len > 8 || o + len > b.length) return null;
  let v = keepMarker ? first : first & (0xff >> len);
  let allOnes = v === 0xff >> len;
  for (let i = 1; i < len; i++) {
    v = v * 256 + b[o + i];
    if (b[o + i] !== 0xff) allOnes = false;
  }
  return { value: v, len, unknown: !keepMarker && allOnes };
}

const readUint = (b, o, n) => {
  let v = 0;
  for (let i = 0; i < n; i++) v = v * 256 + b[o + i];
  return v;
};

// masters read through: their children are parsed in sequence, as if at the same level
const THROUGH = new Set([0x1a45dfa3, 0x18538067, 0x1f43b675, 0xa0, 0x1654ae6b, 0xae, 0xe0, 0x1549a966]);

/**
 * The video track of a WebM file and its frames: `{ codec, width, height, frames:
 * [{ timestampMs, key, offset, length }] }` (the frame's bytes are `bytes.subarray(offset,
 * offset + length)`). Throws on a file that is not WebM.
 */
export function readWebm(bytes) {
  const b = bytes instanceof Uint8Array ? bytes : new Uint8Array(bytes);
  if (readUint(b, 0, 4) !== 0x1a45dfa3) throw new Error('not a WebM file (no EBML header)');
  const out = { codec: null, width: null, height: null, videoTrack: null, frames: [], docType: null };
  const tracks = [];
  let track = null;
  let clusterMs = 0;
  let o = 0;
  while (o < b.length) {
    const id = readVint(b, o, true);
    if (!id) break;
    const sz = readVint(b, o + id.len, false);
    if (!sz) break;
    const body = o + id.len + sz.len;
    const end = sz.unknown ? b.length : Math.min(b.length, body + sz.value);
    if (THROUGH.has(id.value)) {
      if (id.value === 0xae) tracks.push((track = {}));
      o = body;
      continue;
    }
    switch (id.value) {
      case 0x4282:
        out.docType = new TextDecoder().decode(b.subarray(body, end));
        break;
      case 0xd7:
        if (track) track.number = readUint(b, body, end - body);
        break;
      case 0x83:
        if (track) track.type = readUint(b, body, end - body);
        break;
      case 0x86:
        if (track) track.codec = new TextDecoder().decode(b.subarray(body, end));
        break;
      case 0xb0:
        if (track) track.width = readUint(b, body, end - body);
        break;
      case 0xba:
        if (track) track.height = readUint(b, body, end - body);
        break;
      case 0xe7:
        clusterMs = readUint(b, body, end - body);
        break;
      case 0xa3: // SimpleBlock
      case 0xa1: {
        // Block (in a BlockGroup)
        const tn = readVint(b, body, false);
        const rel = new DataView(b.buffer, b.byteOffset + body + tn.len, 2).getInt16(0);
        const flags = b[body + tn.len + 2];
        const video = tracks.find((t) => t.type === 1);
        if (video && tn.value === video.number) {
          out.frames.push({
            timestampMs: clusterMs + rel,
            key: id.value === 0xa3 ? !!(flags & 0x80) : null,
            offset: body + tn.len + 3,
            length: end - (body + tn.len + 3),
          });
        }
        break;
      }
      default:
        break;
    }
    o = end;
  }
  const video = tracks.find((t) => t.type === 1);
  if (video) Object.assign(out, { codec: video.codec, width: video.width, height: video.height, videoTrack: video.number });
  return out;
}
