// The static server (www/serve.mjs) on its own, over real HTTP: what it serves, what it
// refuses, gzip and revalidation. Bytes are compared with the files on disk, decompressed with
// Node's zlib (independent of the server's compression path only in that it inflates).
import { readFileSync, readdirSync } from 'node:fs';
import { request } from 'node:http';
import { gunzipSync } from 'node:zlib';
import { startServer } from '../../www/serve.mjs';

let failed = 0;
function check(name, ok, detail = '') {
  console.log(`${ok ? 'ok  ' : 'FAIL'} serve: ${name}${detail ? ` (${detail})` : ''}`);
  if (!ok) failed += 1;
}

function get(url, path, headers = {}) {
  return new Promise((ok, fail) => {
    const req = request(new URL(path, url), { headers }, (res) => {
      const chunks = [];
      res.on('data', (c) => chunks.push(c));
      res.on('end', () => ok({ status: res.statusCode, headers: res.headers, body: Buffer.concat(chunks) }));
    });
    req.on('error', fail);
    req.end();
  });
}

const server = await startServer({ port: 0 });
try {
  const index = readFileSync(new URL('../../index.html', import.meta.url));

  const plain = await get(server.url, '/');
  check('/ is index.html, uncompressed without Accept-Encoding', plain.status === 200 && plain.body.equals(index) && !plain.headers['content-encoding']);
  check('Content-Length matches the body', Number(plain.headers['content-length']) === plain.body.length);
  check('a Content-Security-Policy restricts the page to itself', /default-src 'self'/.test(plain.headers['content-security-policy'] ?? ''));

  const gz = await get(server.url, '/index.html', { 'Accept-Encoding': 'br, gzip;q=0.8' });
  check('gzip when accepted, inflates to the file', gz.headers['content-encoding'] === 'gzip' && gunzipSync(gz.body).equals(index), `${gz.body.length} of ${index.length} bytes`);
  const refused = await get(server.url, '/index.html', { 'Accept-Encoding': 'gzip;q=0' });
  check('no gzip when refused with q=0', !refused.headers['content-encoding'] && refused.body.equals(index));

  const etag = plain.headers.etag;
  const again = await get(server.url, '/index.html', { 'If-None-Match': etag });
  check('a matching If-None-Match gives 304 with no body', again.status === 304 && again.body.length === 0, `ETag ${etag}`);
  const stale = await get(server.url, '/index.html', { 'If-None-Match': '"stale"' });
  check('a stale ETag gives the file', stale.status === 200 && stale.body.equals(index));

  const wasm = readdirSync(new URL('../../www/pkg/', import.meta.url)).find((f) => f.endsWith('.wasm'));
  if (wasm) {
    const bytes = readFileSync(new URL(`../../www/pkg/${wasm}`, import.meta.url));
    const r = await get(server.url, `/www/pkg/${wasm}`, { 'Accept-Encoding': 'gzip, deflate' });
    check('the wasm bundle goes out gzip with its MIME type and inflates exactly', r.headers['content-type'] === 'application/wasm' && r.headers['content-encoding'] === 'gzip' && gunzipSync(r.body).equals(bytes), `${(bytes.length / 1e6).toFixed(1)} MB -> ${(r.body.length / 1e6).toFixed(1)} MB`);
  }

  for (const path of ['/Cargo.toml', '/src/lib.rs', '/models/heart.safetensors', '/www/../Cargo.toml', '/%2e%2e/%2e%2e/etc/passwd', '/www/', '/nothing.html']) {
    const r = await get(server.url, path);
    check(`${path} is not served`, r.status === 404, `${r.status}`);
  }
  check('listens on 127.0.0.1 only', new URL(server.url).hostname === '127.0.0.1', server.url);
} finally {
  await server.close();
}
if (failed) {
  console.error(`serve: ${failed} check(s) failed`);
  process.exit(1);
}
