// Remote support (issue 16): the operator's page shows the observer link; a supporter's
// page with it watches, one without it is refused with what to do, and after the operator
// revokes the link the supporter's page is closed and told. The bridge runs with
// --observer-link-everywhere, so that pages on this machine count as remote ones.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import path from 'node:path';
import { startBridge, launchBrowser, watchErrors, OUT_DIR, TWIN_FAST } from './lib.mjs';

test('a supporter watches with the observer link, not without it, and not after it is revoked', { timeout: 120000 }, async () => {
  const bridge = await startBridge(['--camera-fps', '5', '--observer-link-everywhere']);
  const browser = await launchBrowser();
  try {
    const op = await browser.newPage({ viewport: { width: 1280, height: 800 } });
    const errors = watchErrors(op);
    await op.goto(`${bridge.url}#token=${bridge.token}`);
    await op.locator('#status', { hasText: 'connected' }).waitFor({ timeout: 20000 });
    await op.waitForFunction(() => document.getElementById('observer-link').value.includes('#observer='), null, { timeout: 10000 });
    const link = await op.locator('#observer-link').inputValue();
    assert.ok(link.startsWith(bridge.url), `the link points at this bridge: ${link}`);
    assert.ok(!link.includes(bridge.token), 'the observer link never carries the operator token');

    // Without the link: refused with what to do.
    const stranger = await browser.newPage({ viewport: { width: 1280, height: 800 } });
    await stranger.goto(bridge.url);
    await stranger.locator('#error', { hasText: 'needs the observer link' }).waitFor({ timeout: 20000 });
    assert.ok(!(await stranger.locator('#status').textContent()).includes('connected'));

    // With it: a read-only view of the camera.
    const supporter = await browser.newPage({ viewport: { width: 1280, height: 800 } });
    await supporter.goto(link);
    await supporter.locator('#status', { hasText: 'connected' }).waitFor({ timeout: 20000 });
    await supporter.locator('#banner', { hasText: 'read-only' }).waitFor({ timeout: 10000 });
    assert.ok(await supporter.locator('#support').isHidden(), 'a supporter is not given the link');
    // Greeted as an observer (issue 27): the banner says it watches, and nothing on the page
    // (banner, error bar, log) speaks of a wrong operator token.
    const banner = await supporter.locator('#banner').textContent();
    assert.match(banner, /You watch read-only with the observer link/, banner);
    const page = await supporter.content();
    assert.ok(!/wrong operator token/i.test(page), 'no "wrong operator token" on the observer link\'s page');
    assert.ok(!/wrong operator token/i.test(await supporter.evaluate(() => document.body.innerText)));
    await supporter.screenshot({ path: path.join(OUT_DIR, 'support-observer.png') });

    // Revoked: the supporter is closed and told; the operator has a new link.
    await op.click('#btn-revoke-observer');
    await op.waitForFunction((old) => {
      const v = document.getElementById('observer-link').value;
      return v.includes('#observer=') && v !== old;
    }, link, { timeout: 10000 });
    await supporter.locator('#error', { hasText: /revoked|not \(or no longer\) valid/ }).waitFor({ timeout: 20000 });
    await op.screenshot({ path: path.join(OUT_DIR, 'support-operator.png') });
    assert.deepEqual(errors, [], 'no page errors on the operator page');
  } finally {
    await browser.close();
    await bridge.stop();
  }
});

test('over https with a self-signed certificate: the operator calibrates, a supporter with the link sees it, one without is refused', { timeout: 300000 }, async () => {
  const cell = path.resolve('../../cells/cone45_vga.json');
  const bridge = await startBridge([...TWIN_FAST, '--tls-self-signed', '--test-hooks', '--cell', cell, '--observer-link-everywhere']);
  assert.ok(bridge.url.startsWith('https://127.0.0.1:'), bridge.url);
  assert.ok(bridge.spki, 'the bridge prints the key to trust');
  // The test trusts exactly this certificate's key, nothing else.
  const browser = await launchBrowser([`--ignore-certificate-errors-spki-list=${bridge.spki}`]);
  try {
    const op = await browser.newPage({ viewport: { width: 1280, height: 800 } });
    const errors = watchErrors(op);
    await op.goto(`${bridge.url}#token=${bridge.token}`);
    await op.locator('#status', { hasText: 'connected' }).waitFor({ timeout: 20000 });
    assert.match(await op.evaluate(() => location.protocol), /^https:$/);
    await op.waitForFunction(() => document.getElementById('observer-link').value.startsWith('https://'), null, { timeout: 10000 });
    const link = await op.locator('#observer-link').inputValue();

    const supporter = await browser.newPage({ viewport: { width: 1280, height: 800 } });
    await supporter.goto(link);
    await supporter.locator('#banner', { hasText: 'read-only' }).waitFor({ timeout: 20000 });
    const stranger = await browser.newPage({ viewport: { width: 1280, height: 800 } });
    await stranger.goto(bridge.url);
    await stranger.locator('#error', { hasText: 'needs the observer link' }).waitFor({ timeout: 20000 });

    await op.locator('#btn-start:enabled').waitFor({ timeout: 30000 });
    await op.fill('#speed', '100');
    await op.click('#btn-start');
    await op.locator('#tool-data', { hasText: /^\$TOOL_DATA\[\d+\]=\{X / }).waitFor({ timeout: 240000 });
    const line = (await op.locator('#tool-data').textContent()).trim();
    const truth = await op.evaluate(async () => (await fetch('/test/ground-truth')).json());
    const m = /X ([-\d.]+),Y ([-\d.]+),Z ([-\d.]+)/.exec(line);
    const [gx, gy, gz] = truth.tcp_flange_mm;
    const dist = Math.hypot(Number(m[1]) - gx, Number(m[2]) - gy, Number(m[3]) - gz);
    console.log(`# over https: ${line}; ${dist.toFixed(4)} mm from the ground truth`);
    assert.ok(dist <= 0.05, `TCP ${dist} mm from the ground truth`);
    await supporter.locator('#tool-data', { hasText: line }).waitFor({ timeout: 20000 });
    await supporter.screenshot({ path: path.join(OUT_DIR, 'https-supporter.png') });
    assert.deepEqual(errors, [], 'no page errors');
  } finally {
    await browser.close();
    await bridge.stop();
  }
});
